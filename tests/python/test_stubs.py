"""The type stubs python/onlinekf/_core.pyi against the built extension onlinekf._core.

The reference is the extension itself: the public names of the module and of each class
(``dir``), whether an attribute is a read-only property, and the parameter names and defaults
that pybind11 writes into the first line of every function's docstring.  The stub is read
with ``ast``; its stub-only bases (``_Persistent``, ``_Predictor``) contribute their members
to the classes that derive from them, and ``enum.Enum`` contributes ``name`` and ``value``.
"""

from __future__ import annotations

import ast
import enum
import inspect
import pathlib
import re

import pytest

from onlinekf import _core

STUB = pathlib.Path(__file__).resolve().parents[2] / "python" / "onlinekf" / "_core.pyi"
TREE = ast.parse(STUB.read_text(encoding="utf-8"))
STUB_CLASSES = {node.name: node for node in TREE.body if isinstance(node, ast.ClassDef)}
STUB_FUNCTIONS = {node.name: node for node in TREE.body if isinstance(node, ast.FunctionDef)}
RUNTIME_CLASSES = sorted(n for n in dir(_core) if not n.startswith("_") and inspect.isclass(getattr(_core, n)))
PYBIND11_OBJECT = _core.LinearSystem.__mro__[-2]  # the base of every bound class


def _public(names):
    return {n for n in names if not n.startswith("_")}


def _members(name: str) -> dict[str, ast.AST | str]:
    """A stub class's members by name (functions and annotated or assigned attributes), its
    stub-only bases' members included; for an enum also ``name`` and ``value``, which it
    inherits from ``enum.Enum`` (given as the string ``"enum.Enum"``)."""
    node = STUB_CLASSES[name]
    out: dict[str, ast.AST | str] = {}
    for base in node.bases:
        base_name = ast.unparse(base)
        if base_name in STUB_CLASSES:
            out.update(_members(base_name))
        elif base_name == "enum.Enum":
            out.update({n: base_name for n in ("name", "value")})
    for item in node.body:
        if isinstance(item, ast.FunctionDef):
            out[item.name] = item
        elif isinstance(item, ast.AnnAssign) and isinstance(item.target, ast.Name):
            out[item.target.id] = item
        elif isinstance(item, ast.Assign):
            out.update({t.id: item for t in item.targets if isinstance(t, ast.Name)})
    return out


def _runtime_members(cls: type) -> set[str]:
    """The public attributes a class adds to pybind11's object."""
    return _public(dir(cls)) - _public(dir(PYBIND11_OBJECT))


def _split_top_level(text: str) -> list[str]:
    """``text`` split at the commas outside brackets and quotes."""
    parts, depth, quote, start = [], 0, None, 0
    for i, ch in enumerate(text):
        if quote:
            quote = None if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch in "([{<":
            depth += 1
        elif ch in ")]}>" and not (ch == ">" and text[i - 1] == "-"):
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    parts.append(text[start:])
    return [p.strip() for p in parts if p.strip()]


def _runtime_parameters(function) -> list[tuple[str, bool]]:
    """(name, has a default) of each parameter, from pybind11's docstring signature, without
    ``self`` and the positional-only marker."""
    doc = function.__doc__ or ""
    name = function.__name__
    match = re.match(rf"{re.escape(name)}\((.*)\) -> ", doc.split("\n", 1)[0])
    assert match, f"no pybind11 signature in the docstring of {name}: {doc[:80]!r}"
    params = []
    for part in _split_top_level(match.group(1)):
        head, _, default = part.partition(" = ")
        param = head.split(":", 1)[0].strip()
        if param not in ("self", "/"):
            params.append((param, bool(default)))
    return params


def _stub_parameters(node: ast.FunctionDef) -> list[tuple[str, bool]]:
    args = node.args
    positional = args.posonlyargs + args.args
    with_default = [False] * (len(positional) - len(args.defaults)) + [True] * len(args.defaults)
    params = list(zip((a.arg for a in positional), with_default))
    params += [(a.arg, d is not None) for a, d in zip(args.kwonlyargs, args.kw_defaults)]
    return [p for p in params if p[0] not in ("self", "cls")]


def _is_property(node: ast.AST) -> bool:
    return isinstance(node, ast.FunctionDef) and any(ast.unparse(d) == "property" for d in node.decorator_list)


def test_every_public_name_of_the_module_has_a_stub_and_every_stub_exists():
    runtime = _public(dir(_core)) | {"__version__"}
    annotated = {n.target.id for n in TREE.body if isinstance(n, ast.AnnAssign) and isinstance(n.target, ast.Name)}
    stubbed = set(STUB_CLASSES) | set(STUB_FUNCTIONS) | annotated
    assert runtime - stubbed == set(), "bound but without a stub"
    # Stub-only helpers are private (_Persistent, _Predictor); type aliases are plain assignments.
    assert _public(set(STUB_CLASSES) | set(STUB_FUNCTIONS)) - runtime == set(), "stubbed but not bound"
    assert len(RUNTIME_CLASSES) >= 13  # the comparisons below are not vacuous


@pytest.mark.parametrize("name", RUNTIME_CLASSES)
def test_every_public_attribute_of_a_class_has_a_stub_and_every_stub_exists(name):
    cls = getattr(_core, name)
    assert name in STUB_CLASSES, f"{name} has no stub"
    runtime, stub = _runtime_members(cls), _public(_members(name))
    assert runtime, f"{name}: no public attributes found (the runtime listing is broken)"
    assert runtime - stub == set(), f"{name}: bound but without a stub"
    assert stub - runtime == set(), f"{name}: stubbed but not bound"


@pytest.mark.parametrize("name", RUNTIME_CLASSES)
def test_properties_are_read_only_in_the_stub_as_in_the_extension(name):
    assert name in STUB_CLASSES, f"{name} has no stub"
    cls, members = getattr(_core, name), _members(name)
    for attr in sorted(_runtime_members(cls)):
        value = inspect.getattr_static(cls, attr)
        if isinstance(value, property):
            assert value.fset is None, f"{name}.{attr} is settable: the stub below assumes read-only properties"
            inherited = members[attr] == "enum.Enum"  # read-only there too
            assert inherited or _is_property(members[attr]), f"{name}.{attr} is a read-only property; stub it as @property"


def _callables():
    for name in sorted(STUB_FUNCTIONS):
        if not name.startswith("_"):
            yield name, getattr(_core, name), STUB_FUNCTIONS[name]
    for cls_name in (n for n in RUNTIME_CLASSES if n in STUB_CLASSES):  # a missing class fails above
        cls, members = getattr(_core, cls_name), _members(cls_name)
        if issubclass(cls, enum.Enum) or "__members__" in dir(cls):
            continue  # pybind11 enums: values, not functions
        for attr, node in sorted(members.items()):
            if (attr.startswith("_") and attr != "__init__") or not isinstance(node, ast.FunctionDef) or _is_property(node):
                continue
            if attr == "__init__" and "__init__" not in vars(cls):
                continue
            yield f"{cls_name}.{attr}", getattr(cls, attr), node


@pytest.mark.parametrize(("label", "function", "node"), list(_callables()), ids=lambda v: v if isinstance(v, str) else "")
def test_stub_parameters_and_defaults_match_the_bound_signature(label, function, node):
    assert _stub_parameters(node) == _runtime_parameters(function), label


def test_the_signature_reader_sees_names_and_defaults():
    # The reader the tests above rely on, on a signature with brackets and a default list.
    params = _runtime_parameters(_core.AggregatedPredictor.__init__)
    assert params[:2] == [("m", False), ("betas", True)] and ("refit", True) in params
    assert _split_top_level("a: list[int] = [1, 2], b: str = 'x,y'") == ["a: list[int] = [1, 2]", "b: str = 'x,y'"]
