"""Every public function, class and method of both packages documents each of
its parameters (numpydoc ``Parameters``), after python-control's
docstrings_test: one walk over every module, so a new module is covered the
day it is written.

It supersedes the per-area docstring tests (io, sysid, stability,
compensation, twin, runtime), including what they checked beyond parameters:
every module has a docstring and declares a non-empty ``__all__``; private modules'
``__all__`` (internal API shared between modules) and
names re-exported from them are documented too; ``*args``/``**kwargs`` are
documented; a function with parameters has a ``Parameters`` section.

Trivial functions may have a one-line docstring instead (:func:`_is_trivial`).
The rule: a function or method is trivial when

* its docstring is a single line,
* its body, the docstring excluded, is at most ``TRIVIAL_LINES`` (10) source
  lines, and
* that line names every parameter but ``self`` and ``cls`` as an inline
  literal, the name between double backquotes (for example ``tau``; a starred
  parameter with its stars, ``**kwargs``), so the line itself says what each
  one is.

A function without parameters needs no ``Parameters`` section in any case.
Classes are not covered: their constructor parameters are always documented.
"""

import ast
import importlib
import inspect
import pkgutil
import re
import textwrap

import pytest

import rths_design
import rths_runtime

PACKAGES = (rths_design, rths_runtime)


def _all_modules():
    """Every module of both packages, private ones included."""
    for package in PACKAGES:
        yield package.__name__
        for info in pkgutil.walk_packages(package.__path__, package.__name__ + "."):
            yield info.name


MODULES = list(_all_modules())


def _public():
    """(qualname, documented object, callable whose signature is checked or None)."""
    seen = set()
    for modname in MODULES:
        module = importlib.import_module(modname)
        for attr in getattr(module, "__all__", ()):
            obj = getattr(module, attr)
            if inspect.isfunction(inspect.unwrap(obj)):  # functools.lru_cache and other wrappers
                obj = inspect.unwrap(obj)
            if not (inspect.isfunction(obj) or inspect.isclass(obj)):
                continue
            home = getattr(obj, "__module__", "")
            if home not in MODULES:
                continue  # from another library: documented there
            if home != modname and attr in getattr(importlib.import_module(home), "__all__", ()):
                continue  # re-exported: checked where it is defined
            if id(obj) in seen:
                continue
            seen.add(id(obj))
            if inspect.isfunction(obj):
                yield f"{modname}.{attr}", obj, obj
                continue
            # an inherited Python __init__ is checked too (its parameters are the class's)
            yield f"{modname}.{attr}", obj, (obj.__init__ if inspect.isfunction(obj.__init__) else None)
            for name, member in vars(obj).items():
                func = member.__func__ if isinstance(member, (classmethod, staticmethod)) else member
                if not name.startswith("_") and inspect.isfunction(func):
                    yield f"{modname}.{attr}.{name}", func, func


PUBLIC = list(_public())

#: Longest body (source lines, docstring excluded) of a function that may have a one-line docstring.
TRIVIAL_LINES = 10


def _is_trivial(func, doc):
    """True if ``func``, documented by ``doc``, may skip ``Parameters`` (the rule in the module docstring)."""
    if "\n" in doc.strip():
        return False
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(func)))
    except (OSError, TypeError, SyntaxError):
        return False  # no source to measure: not trivial
    node = tree.body[0]
    body = node.body[1:] if ast.get_docstring(node) is not None else node.body
    if not body or body[-1].end_lineno - body[0].lineno + 1 > TRIVIAL_LINES:
        return False
    stars = {inspect.Parameter.VAR_POSITIONAL: "*", inspect.Parameter.VAR_KEYWORD: "**"}
    params = [p for n, p in inspect.signature(func).parameters.items() if n not in ("self", "cls")]
    return all(f"``{stars.get(p.kind, '')}{p.name}``" in doc for p in params)


def _field_pattern(param):
    """Regex of a numpydoc parameter line naming ``param``.

    ``name : type``, ``a, name, b : type`` and the starred forms; ``*args`` and
    ``**kwargs`` may also stand alone on their line (numpydoc writes them
    without a type).
    """
    name = re.escape(param.name)
    starred = param.kind in (param.VAR_POSITIONAL, param.VAR_KEYWORD)
    end = r"(:|$)" if starred else ":"
    return rf"^\s*\**(\w+\s*,\s*)*\**{name}(\s*,\s*\**\w+)*\s*{end}"


def test_every_module_has_a_docstring():
    missing = [m for m in MODULES if not importlib.import_module(m).__doc__]
    assert missing == []


def test_every_module_declares_all():
    # The two package roots export nothing but ``__version__``: their
    # subpackages are the API, so they are the one exception.
    roots = {package.__name__ for package in PACKAGES}
    missing = [m for m in MODULES if m not in roots and not getattr(importlib.import_module(m), "__all__", None)]
    assert missing == []


def test_the_walk_reaches_every_area():
    """Guards the walk itself: the areas the superseded tests named are all in it."""
    names = {q.rsplit(".", 1)[0] for q, _, _ in PUBLIC} | {q for q, _, _ in PUBLIC}
    for module in ("rths_design.io.records", "rths_design.sysid.frf", "rths_design.stability.margin",
                   "rths_design.compensation.inverse", "rths_design.compensation.plant",
                   "rths_runtime.bundle", "rths_runtime.dsp", "rths_runtime.card", "rths_runtime.rig",
                   "rths_runtime.log", "rths_runtime.loops", "rths_runtime.twin.card", "rths_runtime.twin.sensors"):
        assert any(n.startswith(module + ".") for n in names), module


@pytest.mark.parametrize("qualname, obj, target", PUBLIC, ids=[q for q, _, _ in PUBLIC])
def test_parameters_are_documented(qualname, obj, target):
    doc = inspect.getdoc(obj)
    assert doc, f"{qualname} has no docstring"
    if target is None:
        return
    if inspect.isclass(obj):
        if target.__doc__:
            doc += "\n" + inspect.getdoc(target)
        owner = next(base for base in obj.__mro__ if vars(base).get("__init__") is target)
        if owner is not obj and owner.__doc__:
            doc += "\n" + inspect.getdoc(owner)  # the base whose __init__ it inherits
    # an implementation of a documented interface method may rely on its docs
    owner = getattr(target, "__qualname__", "").rsplit(".", 1)
    if len(owner) == 2 and not inspect.isclass(obj):
        cls = getattr(importlib.import_module(target.__module__), owner[0].split(".")[0], None)
        for base in getattr(cls, "__mro__", ())[1:]:
            inherited = getattr(base, target.__name__, None)
            if inherited is not None and inherited.__doc__:
                doc += "\n" + inspect.getdoc(inherited)
    params = [p for n, p in inspect.signature(target).parameters.items() if n not in ("self", "cls")]
    if not inspect.isclass(obj) and _is_trivial(target, inspect.getdoc(obj)):
        return
    if params and not inspect.isclass(obj):
        assert re.search(r"^Parameters\n-{3,}$", doc, re.MULTILINE), f"{qualname}: no Parameters section"
    for p in params:
        assert re.search(_field_pattern(p), doc, re.MULTILINE), f"{qualname}: parameter '{p.name}' undocumented"


def _twice(x):
    """Twice ``x``."""
    return 2 * x


def _twice_unnamed(x):
    """Twice the input."""
    return 2 * x


def _twice_two_lines(x):
    """Twice ``x``.

    More text.
    """
    return 2 * x


def _scaled(x, **kwargs):
    """``x`` times ``kwargs["k"]``."""
    return x * kwargs["k"]


def _long(x):
    """Twice ``x``, the long way."""
    y = x
    y = y + 0
    y = y + 0
    y = y + 0
    y = y + 0
    y = y + 0
    y = y + 0
    y = y + 0
    y = y + 0
    y = y + 0
    return 2 * y


def test_the_trivial_rule():
    """The one-line rule of the module docstring, on examples either side of each condition."""
    def trivial(f):
        return _is_trivial(f, inspect.getdoc(f))
    assert trivial(_twice)
    assert not trivial(_twice_unnamed)       # the line does not name ``x``
    assert not trivial(_twice_two_lines)     # more than one line: the full sections apply
    assert not trivial(_scaled)              # ``**kwargs`` must be named with its stars
    assert not trivial(_long)                # 11 body lines
