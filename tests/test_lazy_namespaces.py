"""The lazy package namespaces (jou_lib.lazy): every name a package's ``_EXPORTS`` maps resolves to its
module's object, ``__all__`` names only exported names, and ``dir()`` lists them all — a misspelt or
moved name fails here, not at a user's first use of it."""

from __future__ import annotations

import importlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = sorted(
    ".".join(p.parent.relative_to(ROOT).parts)
    for p in (ROOT / "jou_lib").rglob("__init__.py")
    if "lazy_namespace(" in p.read_text(encoding="utf-8")
)


def test_the_lazy_packages_are_found():
    assert {"jou_lib.io.bags", "jou_lib.plotting", "jou_lib.studies.validation", "jou_lib.cli"} <= set(PACKAGES)


@pytest.mark.parametrize("package", PACKAGES)
def test_every_export_resolves_and_all_names_only_exports(package):
    pkg = importlib.import_module(package)
    exports = pkg._EXPORTS
    assert set(pkg.__all__) <= set(exports), sorted(set(pkg.__all__) - set(exports))
    assert set(exports) <= set(dir(pkg))
    for name, where in exports.items():
        module = importlib.import_module(where, package)
        want = module if where.lstrip(".") == name else getattr(module, name)
        assert getattr(pkg, name) is want, (package, name, where)
