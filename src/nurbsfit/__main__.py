"""``python -m nurbsfit``: the same as the ``nurbsfit`` command."""

from .cli import main

raise SystemExit(main())
