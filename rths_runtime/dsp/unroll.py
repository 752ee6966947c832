"""The straight-line form of a readable per-sample method, generated from its own source.

A loop's step is written once, for a reader, as calls to its blocks::

    a1n = self.num_comp.step(a1)        # a SosFilter
    self.model.advance(a1n)             # a DiscreteModel
    vs = self.model.output("Vs_cmd")

:func:`unroll` reads that method's source (:mod:`inspect`, :mod:`ast`),
replaces every such call by the block's own arithmetic with its coefficients
written as literals (:meth:`SosFilter.unrolled_step
<rths_runtime.dsp.sos.SosFilter.unrolled_step>`,
:meth:`DiscreteModel.unrolled_advance
<rths_runtime.dsp.statespace.DiscreteModel.unrolled_advance>`,
:meth:`~rths_runtime.dsp.statespace.DiscreteModel.unrolled_output`), writes
the named constants ``self.<name>`` as their values, and compiles the result.
The generated text is returned so it can be read, printed and tested against
the readable method; the blocks keep their state in their own lists, so both
forms leave the blocks in the same state.  Python pays per name lookup and
per loop iteration, not per multiply-add: the straight-line form costs under
a quarter of the readable one (``benchmarks/bench_realization.py``).  Only
numbers reach the text from a bundle (their ``repr``, checked finite on
load): the names and the structure are those of the method's own source.

What can be unrolled: top-level statements ``NAME = self.F.step(EXPR)``
(``F`` a filter) and ``self.M.advance(EXPR, ...)`` (``M`` a model), and
``self.M.output("ROW")`` anywhere in a top-level expression, also inside an
``if`` whose test the constants decide; any other use of a block is refused,
so the generated code never falls back on the blocks' methods.

The text is then simplified where the constants decide it (:class:`_Fold`):
an ``if`` or ``x if C else y`` whose test is a constant keeps only the branch
taken, so a feature the bundle leaves off costs nothing; a product with a
literal ``1.0`` is its other factor, a term that is a product with a literal
``0.0`` (a zero coefficient) is left out, and operations on two literals are
done once.  For the floats a step computes with this is the same value, to
the sign of a zero (``0.0 * x`` is not ``0.0`` for an infinite ``x``, whose
sample is lost either way).  The blocks the simplified text no longer reads
are not bound.
"""

from __future__ import annotations

import ast
import inspect
import linecache
import textwrap

from rths_runtime.dsp.sos import SosFilter
from rths_runtime.dsp.statespace import DiscreteModel

__all__ = ["UnrollError", "unroll"]


class UnrollError(ValueError):
    """The method uses a block in a form :func:`unroll` does not inline (the message says where)."""


def _block_call(node, blocks):
    """``(block name, method name)`` when ``node`` is ``self.<block>.<method>(...)``, else None."""
    if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
            and isinstance(node.func.value, ast.Attribute) and isinstance(node.func.value.value, ast.Name)
            and node.func.value.value.id == "self" and node.func.value.attr in blocks):
        return node.func.value.attr, node.func.attr
    return None


class _Expressions(ast.NodeTransformer):
    """Inline ``self.M.output("ROW")`` and the constants ``self.<name>`` in one statement."""

    def __init__(self, unroller):
        self.u = unroller

    def visit_Call(self, node):
        self.generic_visit(node)
        call = _block_call(node, self.u.blocks)
        if call is None or call[1] != "output":
            return node
        name = call[0]
        model = self.u.blocks[name]
        if not (isinstance(model, DiscreteModel) and len(node.args) == 1 and not node.keywords
                and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)):
            raise UnrollError(f"line {node.lineno}: self.{name}.output takes one row name as a string literal")
        z_names, u_names = self.u.model_names(name)
        text = model.unrolled_output(node.args[0].value, z_names, u_names)
        return ast.parse(text, mode="eval").body

    def visit_Attribute(self, node):
        self.generic_visit(node)
        if isinstance(node.value, ast.Name) and node.value.id == "self" and node.attr in self.u.constants:
            if not isinstance(node.ctx, ast.Load):
                raise UnrollError(f"line {node.lineno}: self.{node.attr} is a constant of the unrolled step")
            return ast.copy_location(ast.Constant(self.u.constants[node.attr]), node)
        return node


def _number(node):
    """The float a literal node holds, else None (``-c`` is one once :class:`_Fold` has visited it)."""
    if isinstance(node, ast.Constant) and type(node.value) is float:
        return node.value
    return None


class _Fold(ast.NodeTransformer):
    """Simplify a statement where literals decide it (the module's docstring says what and how exactly)."""

    def visit_UnaryOp(self, node):
        self.generic_visit(node)
        if isinstance(node.op, ast.USub) and _number(node.operand) is not None:
            return ast.copy_location(ast.Constant(-node.operand.value), node)
        if isinstance(node.op, ast.Not) and isinstance(node.operand, ast.Constant):
            return ast.copy_location(ast.Constant(not node.operand.value), node)
        return node

    def visit_IfExp(self, node):
        self.generic_visit(node)
        if isinstance(node.test, ast.Constant):
            return node.body if node.test.value else node.orelse
        return node

    def visit_BinOp(self, node):
        self.generic_visit(node)
        a, b = _number(node.left), _number(node.right)
        op = type(node.op)
        if a is not None and b is not None and op in _ARITHMETIC and not (op is ast.Div and b == 0.0):
            return ast.copy_location(ast.Constant(_ARITHMETIC[op](a, b)), node)
        if op is ast.Mult:
            if (a == 0.0 and _pure(node.right)) or (b == 0.0 and _pure(node.left)):
                return ast.copy_location(ast.Constant(0.0), node)
            if a == 1.0:
                return node.right
            if b == 1.0:
                return node.left
        if op is ast.Div and b == 1.0:
            return node.left
        if op in (ast.Add, ast.Sub) and b == 0.0:
            return node.left
        if op is ast.Add and a == 0.0:
            return node.right
        if op is ast.Sub and a == 0.0:
            return ast.copy_location(ast.UnaryOp(ast.USub(), node.right), node)
        return node


def _pure(node):
    """True when evaluating ``node`` has no effect but its value (no call, no assignment expression)."""
    effects = (ast.Call, ast.NamedExpr, ast.Await, ast.Yield, ast.YieldFrom)
    return not any(isinstance(n, effects) for n in ast.walk(node))


_ARITHMETIC = {ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b, ast.Mult: lambda a, b: a * b,
               ast.Div: lambda a, b: a / b}


class _Unroller:
    def __init__(self, blocks, constants):
        self.blocks = dict(blocks)
        self.constants = dict(constants or {})
        self.namespace = {}  # the blocks' state lists, bound once for the generated code
        self.prologue = []  # statements binding those lists to locals
        self.current = {}  # model name -> (state names, input names) after the last unrolled advance
        for name, block in self.blocks.items():
            if isinstance(block, SosFilter):
                self.namespace[f"_{name}_state"] = block.state_list
                self.prologue.append(f"_{name}_s = _{name}_state")
            elif isinstance(block, DiscreteModel):
                self.namespace[f"_{name}_zlist"] = block.z
                self.namespace[f"_{name}_ulist"] = block.u
                self.prologue += [f"_{name}_z = _{name}_zlist", f"_{name}_ul = _{name}_ulist"]
            else:
                raise UnrollError(f"block {name!r}: cannot unroll a {type(block).__name__}")

    def model_names(self, name):
        """State and input expressions of model ``name`` at this point of the step."""
        if name in self.current:
            return self.current[name]
        model = self.blocks[name]
        return [f"_{name}_z[{i}]" for i in range(model.n)], [f"_{name}_ul[{j}]" for j in range(model.m)]

    def statement(self, stmt):
        """The statements that replace ``stmt``, simplified (:class:`_Fold`)."""
        if isinstance(stmt, ast.If):
            test = _Fold().visit(_Expressions(self).visit(stmt.test))
            if isinstance(test, ast.Constant):  # decided by the constants: the branch taken only
                return [s for branch in (stmt.body if test.value else stmt.orelse) for s in self.statement(branch)]
        out = []
        for s in self._statement(stmt):
            s = _Fold().visit(s)
            if not (isinstance(s, ast.Assign) and len(s.targets) == 1 and isinstance(s.targets[0], ast.Name)
                    and isinstance(s.value, ast.Name) and s.targets[0].id == s.value.id):  # x = x
                out.append(s)
        return out

    def _statement(self, stmt):
        value = stmt.value if isinstance(stmt, (ast.Assign, ast.Expr)) else None
        call = _block_call(value, self.blocks) if value is not None else None
        if call is not None:
            name, method = call
            block = self.blocks[name]
            args = [ast.unparse(_Expressions(self).visit(a)) for a in value.args]
            if (method == "step" and isinstance(block, SosFilter) and isinstance(stmt, ast.Assign)
                    and len(stmt.targets) == 1 and isinstance(stmt.targets[0], ast.Name) and len(args) == 1
                    and not value.keywords):
                lines = [f"_{name}_x = {args[0]}"]
                lines += block.unrolled_step(f"_{name}_x", stmt.targets[0].id, f"_{name}_s", f"_{name}_")
                return ast.parse("\n".join(lines)).body
            if method == "advance" and isinstance(block, DiscreteModel) and isinstance(stmt, ast.Expr) \
                    and not value.keywords:
                lines, z_names, u_names = block.unrolled_advance(args, f"_{name}_")
                self.current[name] = (z_names, u_names)
                return ast.parse("\n".join(lines)).body
        if isinstance(stmt, (ast.Assign, ast.AugAssign, ast.AnnAssign, ast.Expr, ast.Return)):
            return [_Expressions(self).visit(stmt)]
        if self._uses_blocks(stmt):
            raise UnrollError(f"line {stmt.lineno}: a block is used inside a compound statement")
        return [stmt]

    def _uses_blocks(self, node):
        return any(isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name) and n.value.id == "self"
                   and n.attr in self.blocks for n in ast.walk(node))


def unroll(function, blocks, constants=None):
    """Compile the straight-line form of a readable per-sample method.

    Parameters
    ----------
    function : function
        The readable method (``def step(self, ...)``), defined in a source
        file :mod:`inspect` can read.
    blocks : dict of str to SosFilter or DiscreteModel
        The blocks the method reaches as ``self.<name>``, with the
        coefficients and the state lists the generated code uses.
    constants : dict of str to float, bool or str, optional
        Attributes ``self.<name>`` the method only reads, written as literals.

    Returns
    -------
    function : function
        The generated method: same signature and results as ``function`` for
        this instance's blocks; bind it with :class:`types.MethodType`.
    source : str
        Its Python text, exactly what was compiled.

    Raises
    ------
    UnrollError
        When the method uses a block in a form that is not inlined.
    OSError
        When the method's source cannot be read.
    """
    tree = ast.parse(textwrap.dedent(inspect.getsource(function)))
    fdef = tree.body[0]
    if not isinstance(fdef, ast.FunctionDef):
        raise UnrollError(f"{function.__qualname__} is not a plain function")
    fdef.decorator_list = []
    u = _Unroller(blocks, constants)
    body = []
    doc = ast.get_docstring(fdef, clean=False)
    statements = fdef.body[1:] if doc is not None else fdef.body
    for stmt in statements:
        body += u.statement(stmt)
    if any(u._uses_blocks(stmt) for stmt in body):
        raise UnrollError(f"{function.__qualname__}: a block is used in a form that is not inlined")
    summary = (doc or "").strip().splitlines()[0] if doc else function.__qualname__
    read = {n.id for stmt in body for n in ast.walk(stmt) if isinstance(n, ast.Name)}
    prologue = [s for s in ast.parse("\n".join(u.prologue)).body if s.targets[0].id in read]  # blocks still read
    fdef.body = ([ast.Expr(ast.Constant(f"{summary} (unrolled from {function.__qualname__})"))] + prologue + body)
    source = ast.unparse(ast.fix_missing_locations(tree)) + "\n"
    filename = f"<unrolled {function.__module__}.{function.__qualname__} at {id(blocks):#x}>"
    linecache.cache[filename] = (len(source), None, source.splitlines(True), filename)  # readable tracebacks
    namespace = dict(function.__globals__)
    namespace.update(u.namespace)
    exec(compile(source, filename, "exec"), namespace)  # noqa: S102 - text generated above from our own source
    return namespace[fdef.name], source
