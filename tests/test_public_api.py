"""The flat public API: every advertised name resolves to the object of its sub-package."""

import importlib

import pytest

import nurbsfit


@pytest.mark.parametrize("name", [n for n in nurbsfit.__all__ if n != "__version__"])
def test_every_public_name_resolves(name):
    obj = getattr(nurbsfit, name)
    module = nurbsfit._LAZY.get(name)
    if module is not None:
        target = getattr(importlib.import_module(module), name)
        if name == "segment":   # the package nurbsfit.segment is callable as its function
            obj = getattr(obj, "segment", obj)
        assert obj is target


def test_unknown_name_raises_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        nurbsfit.nope  # noqa: B018
