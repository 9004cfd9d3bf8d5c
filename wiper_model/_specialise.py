"""Fold boolean flags out of a function's source, and unroll its loop: the stepper's hot loops.

:func:`specialise` parses a template (ordinary Python source), replaces the names given as flags
by their constant values and removes the branches the constants decide: ``if`` / ``elif`` /
``else`` statements, ``a if FLAG else b`` expressions, ``not FLAG`` and ``and`` / ``or``
chains.  ``and`` / ``or`` chains are folded as conditions (their operands must be free of
side effects, e.g. comparisons), which is how the template uses them.

With ``unroll``, every ``while`` loop whose body has a *commit* (a statement
``a, b, ... = a1, b1, ...`` of plain names, the new values becoming the loop's state) is unrolled
by two: ``S; commit; T`` becomes ``S; T; if not test: commit; break; S'; T'`` where ``S'``, ``T'``
are ``S``, ``T`` with the commit's names swapped (``a`` <-> ``a1``) and every ``break`` of ``S'``
preceded by the commit (the state is then in the ``a1`` names).  The second copy computes from
the first copy's results in place, so the commit runs only on the way out.  ``S`` must read the
``a1`` names only after it writes them, and must not leave the loop other than by ``break``.

Nothing else changes: every expression is the template's, in its order, so the result computes the
same floats bit for bit as the template with the flags bound at run time.  The code keeps the
template's line numbers (both copies of an unrolled loop) and the template is registered with
:mod:`linecache` under the code's file name, so tracebacks and profilers show the template's
lines; :func:`source` gives the transformed source for reading.
"""
from __future__ import annotations

import ast
import copy
import linecache
import pickle


class _Fold(ast.NodeTransformer):
    def __init__(self, flags: dict):
        self.flags = flags

    def visit_Name(self, node):
        if isinstance(node.ctx, ast.Load) and node.id in self.flags:
            return ast.copy_location(ast.Constant(bool(self.flags[node.id])), node)
        return node

    def visit_UnaryOp(self, node):
        self.generic_visit(node)
        if isinstance(node.op, ast.Not) and isinstance(node.operand, ast.Constant):
            return ast.copy_location(ast.Constant(not node.operand.value), node)
        return node

    def visit_BoolOp(self, node):
        self.generic_visit(node)
        decisive = isinstance(node.op, ast.Or)  # the constant that decides the chain
        rest = []
        for v in node.values:
            if isinstance(v, ast.Constant):
                if bool(v.value) == decisive:
                    return ast.copy_location(ast.Constant(decisive), node)
            else:
                rest.append(v)
        if not rest:
            return ast.copy_location(ast.Constant(not decisive), node)
        if len(rest) == 1:
            return rest[0]
        node.values = rest
        return node

    def visit_IfExp(self, node):
        self.generic_visit(node)
        if isinstance(node.test, ast.Constant):
            return node.body if node.test.value else node.orelse
        return node

    def visit_If(self, node):
        self.generic_visit(node)
        if isinstance(node.test, ast.Constant):
            return node.body if node.test.value else node.orelse  # (an empty list drops the if)
        return node


def _fill_empty_bodies(tree):
    """``pass`` in the bodies the folding emptied (an empty ``else`` is no ``else``)."""
    for node in ast.walk(tree):
        if getattr(node, "body", None) == []:
            node.body.append(ast.Pass())
    return tree


class _Rename(ast.NodeTransformer):
    def __init__(self, names: dict):
        self.names = names

    def visit_Name(self, node):
        if node.id in self.names:
            return ast.copy_location(ast.Name(self.names[node.id], node.ctx), node)
        return node


class _CommitBeforeBreak(ast.NodeTransformer):
    def __init__(self, commit):
        self.commit = commit

    def visit_Break(self, node):
        return [copy.deepcopy(self.commit), node]

    def visit_While(self, node):  # a nested loop's break is its own
        return node

    visit_For = visit_While


def _is_commit(stmt) -> bool:
    return (isinstance(stmt, ast.Assign) and len(stmt.targets) == 1
            and isinstance(stmt.targets[0], ast.Tuple) and isinstance(stmt.value, ast.Tuple)
            and len(stmt.targets[0].elts) == len(stmt.value.elts)
            and all(isinstance(e, ast.Name) for e in stmt.targets[0].elts + stmt.value.elts))


class _Unroll(ast.NodeTransformer):
    def visit_While(self, node):
        self.generic_visit(node)
        k = next((j for j, stmt in enumerate(node.body) if _is_commit(stmt)), None)
        if k is None or node.orelse:
            return node
        first, commit, rest = node.body[:k], node.body[k], node.body[k + 1:]
        pairs = [(a.id, b.id) for a, b in zip(commit.targets[0].elts, commit.value.elts)]
        swap = dict(pairs + [(b, a) for a, b in pairs])
        fresh = pickle.loads(pickle.dumps(first + rest))  # a deep copy (3x faster than copy.deepcopy)
        second = [_CommitBeforeBreak(commit).visit(_Rename(swap).visit(s)) for s in fresh]
        leave = ast.If(test=ast.UnaryOp(ast.Not(), copy.deepcopy(node.test)),
                       body=[copy.deepcopy(commit), ast.Break()], orelse=[])
        body = first + rest + [leave]
        for s in second:
            body.extend(s if isinstance(s, list) else [s])
        node.body = body
        return node


def _transform(template: str, flags: dict, unroll: bool):
    tree = _fill_empty_bodies(_Fold(flags).visit(ast.parse(template)))
    if unroll:
        tree = _Unroll().visit(tree)
    return ast.fix_missing_locations(tree)


def specialise(template: str, flags: dict, filename: str, namespace: dict, unroll: bool = False) -> dict:
    """Execute ``template`` with ``flags`` folded in (and its loops unrolled by two with ``unroll``)
    in a copy of ``namespace``; returns that namespace.  ``template`` is registered in
    :mod:`linecache` as ``filename``, the code's file name."""
    linecache.cache[filename] = (len(template), None, template.splitlines(True), filename)
    ns = dict(namespace)
    exec(compile(_transform(template, flags, unroll), filename, "exec"), ns)
    return ns


def source(template: str, flags: dict, unroll: bool = False) -> str:
    """The source :func:`specialise` executes (for reading and for tests)."""
    return ast.unparse(_transform(template, flags, unroll)) + "\n"
