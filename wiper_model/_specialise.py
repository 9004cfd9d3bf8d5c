"""Fold boolean flags out of a function's source: the stepper's per-mode hot loops.

:func:`specialise` parses a template (ordinary Python source), replaces the names given as flags
by their constant values and removes the branches the constants decide: ``if`` / ``elif`` /
``else`` statements, ``a if FLAG else b`` expressions, ``not FLAG`` and ``and`` / ``or``
chains.  Nothing else changes: every remaining expression is the template's, in its order, so
the folded function computes the same floats bit for bit as the template with the flags bound
at run time.  ``and`` / ``or`` chains are folded as conditions (their operands must be free of
side effects, e.g. comparisons), which is how the template uses them.

The folded source is registered with :mod:`linecache` under its file name, so tracebacks and
profilers show the specialised lines.
"""
from __future__ import annotations

import ast
import linecache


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
            return (node.body if node.test.value else node.orelse) or [ast.Pass()]
        return node


def specialise(template: str, flags: dict, filename: str, namespace: dict) -> dict:
    """Execute ``template`` with ``flags`` folded in, in a copy of ``namespace``; returns that namespace.

    The folded source (``ast.unparse``) is registered in :mod:`linecache` as ``filename``.
    """
    tree = ast.fix_missing_locations(_Fold(flags).visit(ast.parse(template)))
    source = ast.unparse(tree) + "\n"
    tree = ast.parse(source)  # line numbers of the folded source, for tracebacks
    linecache.cache[filename] = (len(source), None, source.splitlines(True), filename)
    ns = dict(namespace)
    exec(compile(tree, filename, "exec"), ns)
    ns["__source__"] = source
    return ns
