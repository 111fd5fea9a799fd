"""Safe arithmetic-expression parser for fuzzylite ``Function`` terms.

Formulas come from ``.fll`` files written by other people, so they are never handed to
Python's ``eval``/``exec``/``compile``.  Instead a small hand-written tokenizer and an
iterative operator-precedence (shunting-yard) parser turn the text into a postfix-encoded
syntax tree: a flat tuple of instruction tuples.  Being flat, the tree is hashable,
compares in constant stack depth and is evaluated by a loop rather than by recursion, so
no input -- however long or deeply nested -- can raise ``RecursionError``.

Grammar (fuzzylite 6 ``Function``), precedence from low to high::

    or
    and
    +  -            (binary, left associative)
    *  /  %         (left associative; % is C fmod)
    -  +  !  not    (unary prefix)
    ^               (power, right associative; binds tighter than unary minus)
    ~               (unary negation, fuzzylite's first-order operator: tightest)

``**`` is read as ``^`` (pyfuzzylite 8 spells power both ways).

so ``-2^2 == -4``, ``~2^2 == 4``, ``2^3^2 == 512`` and ``2^-1 == 0.5``.  Function calls
use parentheses and commas; ``pi``, ``e``, ``inf`` and ``nan`` are constants (fuzzylite
reads the last two as numbers); any other name is a variable.
"""

from __future__ import annotations

import dataclasses
import decimal
import math
import re
from collections.abc import Callable, Mapping
from typing import Any

import jax
import jax.numpy as jnp

from ds_jax.fuzzy._errors import FllError

__all__ = ["Expression", "parse_expression"]

MAX_LENGTH = 10_000
"""Longest formula (in characters) that :func:`parse_expression` accepts."""

MAX_DEPTH = 200
"""Deepest parenthesis / function-call nesting that :func:`parse_expression` accepts."""

# --------------------------------------------------------------------------------------
# Numeric semantics (pure jax.numpy, so jit / vmap / grad all work)
# --------------------------------------------------------------------------------------


def _truth(cond: jax.Array, *like: Any) -> jax.Array:
    """Map a boolean array to 1.0/0.0 in the floating dtype of ``like``."""
    # A bool has no tangent, so this is differentiable (with zero derivative).
    return jnp.asarray(cond).astype(jnp.result_type(*like, float))


def _round_half_away(x: jax.Array) -> jax.Array:
    """C ``round``: nearest integer, halfway cases away from zero (``-0.3 -> -0.0``)."""
    t = jnp.trunc(x)
    # x - trunc(x) is exact in binary floating point; inf - inf = nan keeps inf unchanged.
    return jnp.where(jnp.abs(x - t) >= 0.5, t + jnp.sign(x), t)


_UNARY_FUNCTIONS: dict[str, Callable[[Any], jax.Array]] = {
    "abs": jnp.abs,
    "fabs": jnp.abs,
    "acos": jnp.arccos,
    "asin": jnp.arcsin,
    "atan": jnp.arctan,
    "acosh": jnp.arccosh,
    "asinh": jnp.arcsinh,
    "atanh": jnp.arctanh,
    "ceil": jnp.ceil,
    "cos": jnp.cos,
    "cosh": jnp.cosh,
    "exp": jnp.exp,
    "expm1": jnp.expm1,
    "floor": jnp.floor,
    "log": jnp.log,
    "log10": jnp.log10,
    "log1p": jnp.log1p,
    "round": _round_half_away,
    "sin": jnp.sin,
    "sinh": jnp.sinh,
    "sqrt": jnp.sqrt,
    "tan": jnp.tan,
    "tanh": jnp.tanh,
}

_BINARY_FUNCTIONS: dict[str, Callable[[Any, Any], jax.Array]] = {
    "pow": jnp.power,
    "atan2": jnp.arctan2,
    "fmod": jnp.fmod,
    # C fmin/fmax: a NaN argument is ignored in favour of the other one.
    "min": jnp.fmin,
    "max": jnp.fmax,
    "eq": lambda a, b: _truth(a == b, a, b),
    "neq": lambda a, b: _truth(a != b, a, b),
    "gt": lambda a, b: _truth(a > b, a, b),
    "ge": lambda a, b: _truth(a >= b, a, b),
    "lt": lambda a, b: _truth(a < b, a, b),
    "le": lambda a, b: _truth(a <= b, a, b),
}

_ARITY: dict[str, int] = {
    **{name: 1 for name in _UNARY_FUNCTIONS},
    **{name: 2 for name in _BINARY_FUNCTIONS},
}

_CONSTANTS: dict[str, float] = {"pi": math.pi, "e": math.e, "inf": math.inf, "nan": math.nan}

_BINARY_OPERATORS: dict[str, Callable[[Any, Any], jax.Array]] = {
    "or": lambda a, b: _truth((a != 0) | (b != 0), a, b),
    "and": lambda a, b: _truth((a != 0) & (b != 0), a, b),
    "+": jnp.add,
    "-": jnp.subtract,
    "*": jnp.multiply,
    "/": jnp.divide,
    "%": jnp.fmod,
    "^": jnp.power,
}

_UNARY_OPERATORS: dict[str, Callable[[Any], jax.Array]] = {
    "-": jnp.negative,
    "!": lambda a: _truth(a == 0, a),
    "~": jnp.negative,
}

# Binding strengths.  Unary prefix operators sit between * / % and ^.
_PREC_OR, _PREC_AND, _PREC_ADD, _PREC_MUL, _PREC_UNARY, _PREC_POW, _PREC_ATOM = range(1, 8)

# fuzzylite's '~' (negate) is a first-order operator like '!' there: it binds tighter
# than '^', so '~2^2' is (-2)^2
_PREC_NEG = _PREC_POW + 0.5
_UNARY_PRECEDENCE = {"-": _PREC_UNARY, "+": _PREC_UNARY, "!": _PREC_UNARY, "~": _PREC_NEG}

_BINARY_PRECEDENCE: dict[str, int] = {
    "or": _PREC_OR,
    "and": _PREC_AND,
    "+": _PREC_ADD,
    "-": _PREC_ADD,
    "*": _PREC_MUL,
    "/": _PREC_MUL,
    "%": _PREC_MUL,
    "^": _PREC_POW,
}
_RIGHT_ASSOCIATIVE = frozenset({"^"})

# --------------------------------------------------------------------------------------
# Tokenizer
# --------------------------------------------------------------------------------------

_NUMBER_RE = re.compile(r"(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_NAME_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_.]*")
_WORD_CHARS = frozenset("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789_.")
_DIGITS = frozenset("0123456789")
_WHITESPACE = frozenset(" \t\r\n\f\v")
_SYMBOLS = frozenset("+-*/%^!~(),")
_KEYWORD_OPERATORS = frozenset({"and", "or", "not"})

# Token kinds.
_NUM, _NAME, _SYM, _END = "number", "name", "symbol", "end"


def _shorten(text: str, limit: int = 80) -> str:
    """Abbreviate a long formula for error messages."""
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _tokenize(text: str) -> list[tuple[str, Any, str]]:
    """Split ``text`` into ``(kind, value, source_text)`` tokens, ending with an END token."""
    tokens: list[tuple[str, Any, str]] = []
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if c in _WHITESPACE:
            i += 1
        elif c in _DIGITS or c == ".":
            match = _NUMBER_RE.match(text, i)
            end = match.end() if match else i
            if match is None or (end < n and text[end] in _WORD_CHARS):
                bad_end = end
                while bad_end < n and text[bad_end] in _WORD_CHARS:
                    bad_end += 1
                bad = text[i : max(bad_end, i + 1)]
                raise FllError(f"bad number {bad!r} in formula {_shorten(text)!r}", token=bad)
            literal = match.group()
            value = float(literal)
            if not math.isfinite(value):
                raise FllError(
                    f"number {literal!r} out of range in formula {_shorten(text)!r}", token=literal
                )
            tokens.append((_NUM, value, literal))
            i = end
        elif c in _WORD_CHARS:  # a letter or underscore (digits and '.' handled above)
            match = _NAME_RE.match(text, i)
            assert match is not None
            tokens.append((_NAME, match.group(), match.group()))
            i = match.end()
        elif c == "*" and text.startswith("**", i):  # pyfuzzylite 8's power, as '^'
            tokens.append((_SYM, "^", "**"))
            i += 2
        elif c in _SYMBOLS:
            tokens.append((_SYM, c, c))
            i += 1
        else:
            raise FllError(f"unexpected character {c!r} in formula {_shorten(text)!r}", token=c)
    tokens.append((_END, None, "end of formula"))
    return tokens


# --------------------------------------------------------------------------------------
# Parser: iterative shunting-yard producing postfix instructions
# --------------------------------------------------------------------------------------
#
# Instructions (the postfix-encoded syntax tree):
#   ("num", value)          push a finite, non-negative float literal
#   ("const", name)         push pi or e
#   ("var", name)           push env[name]
#   ("unary", op)           op in {"-", "!", "~"}
#   ("binary", op)          op in _BINARY_OPERATORS
#   ("call", name, arity)   call a function on the top `arity` values

# Operator-stack entries.
_OP_UNARY, _OP_BINARY, _OP_PAREN, _OP_CALL = "unary", "binary", "paren", "call"


def _describe(token: tuple[str, Any, str]) -> str:
    return "end of formula" if token[0] == _END else repr(token[2])


def _parse(text: str) -> tuple[tuple[tuple[Any, ...], ...], tuple[str, ...]]:
    tokens = _tokenize(text)
    output: list[tuple[Any, ...]] = []
    variables: dict[str, None] = {}  # insertion-ordered set
    # Entries: [kind, op_or_name, precedence, argument_count]
    stack: list[list[Any]] = []
    depth = 0
    expect_operand = True

    def fail(message: str, token: tuple[str, Any, str]) -> FllError:
        shown = None if token[0] == _END else token[2]
        return FllError(f"{message} in formula {_shorten(text)!r}", token=shown)

    def pop_operator() -> None:
        kind, op, _, _ = stack.pop()
        if op == "+" and kind == _OP_UNARY:
            return  # unary plus is the identity and leaves no trace in the tree
        output.append((kind, op))

    def close_group(token: tuple[str, Any, str]) -> list[Any]:
        """Pop operators down to the innermost open paren/call and return that entry."""
        while stack and stack[-1][0] in (_OP_UNARY, _OP_BINARY):
            pop_operator()
        if not stack:
            if token[2] == ",":
                raise fail("comma outside of a function call", token)
            raise fail("unbalanced parentheses: unexpected ')'", token)
        return stack[-1]

    index = -1
    while index + 1 < len(tokens):
        index += 1
        token = tokens[index]
        kind, value, _ = token
        if expect_operand:
            if kind == _NUM:
                output.append(("num", value))
                expect_operand = False
            elif kind == _NAME and value == "not":
                stack.append([_OP_UNARY, "!", _PREC_UNARY, 0])
            elif kind == _NAME and value in _KEYWORD_OPERATORS:
                raise fail(f"missing operand before operator {value!r}", token)
            elif kind == _NAME and tokens[index + 1][:2] == (_SYM, "("):
                if value not in _ARITY:
                    raise fail(f"unknown function {value!r}", token)
                index += 1  # the call entry stands for the '(' as well
                depth += 1
                if depth > MAX_DEPTH:
                    raise fail(f"nesting deeper than {MAX_DEPTH} levels", tokens[index])
                stack.append([_OP_CALL, value, 0, 0])
            elif kind == _NAME:
                if value in _ARITY:
                    raise fail(f"function {value!r} must be followed by '('", token)
                if value in _CONSTANTS:
                    output.append(("const", value))
                else:
                    output.append(("var", value))
                    variables.setdefault(value, None)
                expect_operand = False
            elif kind == _SYM and value in _UNARY_PRECEDENCE:
                stack.append([_OP_UNARY, value, _UNARY_PRECEDENCE[value], 0])
            elif kind == _SYM and value == "(":
                depth += 1
                if depth > MAX_DEPTH:
                    raise fail(f"nesting deeper than {MAX_DEPTH} levels", token)
                stack.append([_OP_PAREN, "(", 0, 0])
            elif kind == _SYM and value == ")" and stack and stack[-1][0] == _OP_CALL:
                if stack[-1][3]:  # e.g. "max(1, )"
                    raise fail("missing operand before ')'", token)
                name = stack[-1][1]
                raise fail(
                    f"wrong number of arguments to {name!r}: expected {_ARITY[name]}, got 0",
                    token,
                )
            elif kind == _SYM and value == ")" and not stack:
                raise fail("unbalanced parentheses: unexpected ')'", token)
            elif kind == _END:
                if not output and not stack:
                    raise FllError(f"empty formula {text!r}")  # text is whitespace only
                raise fail("unexpected end of formula: missing operand", token)
            else:
                raise fail(f"missing operand before {_describe(token)}", token)
        else:
            if (kind == _SYM and value in _BINARY_PRECEDENCE) or (
                kind == _NAME and value in ("and", "or")
            ):
                prec = _BINARY_PRECEDENCE[value]
                right = value in _RIGHT_ASSOCIATIVE
                while stack and stack[-1][0] in (_OP_UNARY, _OP_BINARY):
                    top_prec = stack[-1][2]
                    if top_prec > prec or (top_prec == prec and not right):
                        pop_operator()
                    else:
                        break
                stack.append([_OP_BINARY, value, prec, 0])
                expect_operand = True
            elif kind == _SYM and value == ")":
                entry = close_group(token)
                stack.pop()
                depth -= 1
                if entry[0] == _OP_CALL:
                    name, count = entry[1], entry[3] + 1
                    if count != _ARITY[name]:
                        raise fail(
                            f"wrong number of arguments to {name!r}: "
                            f"expected {_ARITY[name]}, got {count}",
                            token,
                        )
                    output.append(("call", name, count))
            elif kind == _SYM and value == ",":
                entry = close_group(token)
                if entry[0] != _OP_CALL:
                    raise fail("comma outside of a function call", token)
                entry[3] += 1
                if entry[3] >= _ARITY[entry[1]]:
                    raise fail(
                        f"wrong number of arguments to {entry[1]!r}: "
                        f"expected {_ARITY[entry[1]]}, got more",
                        token,
                    )
                expect_operand = True
            elif kind == _END:
                while stack:
                    if stack[-1][0] in (_OP_PAREN, _OP_CALL):
                        raise fail("unbalanced parentheses: missing ')'", token)
                    pop_operator()
            else:
                raise fail(f"unexpected {_describe(token)} (missing operator?)", token)
    return tuple(output), tuple(variables)


# --------------------------------------------------------------------------------------
# Expression
# --------------------------------------------------------------------------------------


def _format_number(value: float) -> str:
    """Shortest literal that parses back to exactly ``value`` (finite, non-negative).

    The significant digits are those of ``repr`` (the shortest that round-trip); every
    placement of the decimal point, with or without an exponent, is tried and the
    shortest text wins, positional notation on ties: ``2.0 -> 2``, ``0.5 -> .5``,
    ``100.0 -> 100``, ``1e16 -> 1e16``, ``1.5e-07 -> 15e-8``.
    """
    if value == 0:
        return "0"
    # as_tuple() is exact (no rounding by the thread's decimal context).
    _, digit_tuple, exponent = decimal.Decimal(repr(value)).as_tuple()
    assert isinstance(exponent, int)
    digits = "".join(map(str, digit_tuple)).lstrip("0")
    stripped = digits.rstrip("0")
    exponent += len(digits) - len(stripped)
    digits = stripped
    n = len(digits)
    # Positional notation: value == int(digits) * 10**exponent.
    if exponent >= 0:
        best = digits + "0" * exponent
    elif n + exponent > 0:
        best = f"{digits[: n + exponent]}.{digits[n + exponent :]}"
    else:
        best = "." + "0" * -(n + exponent) + digits
    for k in range(n + 1):  # k digits before the point, then an exponent
        mantissa = digits[:k] + (f".{digits[k:]}" if k < n else "")
        power = exponent + n - k
        candidate = mantissa + (f"e{power}" if power else "")
        if len(candidate) < len(best):
            best = candidate
    return best


def _as_float_array(value: Any) -> jax.Array:
    array = jnp.asarray(value)
    if not jnp.issubdtype(array.dtype, jnp.inexact):
        array = array.astype(jnp.result_type(float))
    return array


@dataclasses.dataclass(frozen=True)
class Expression:
    """A parsed fuzzylite ``Function`` formula.

    Instances are immutable and hashable, so they can be passed as static arguments to
    :func:`jax.jit`.  Build them with :func:`parse_expression`.

    Attributes:
        text: the original formula.
        variables: free variable names in order of first appearance, without duplicates
            and without the constants ``pi``, ``e``, ``inf`` and ``nan``.
    """

    text: str
    variables: tuple[str, ...]
    _ast: tuple[tuple[Any, ...], ...] = dataclasses.field(repr=False)
    """Postfix-encoded syntax tree: a flat tuple of instruction tuples."""

    def __call__(self, env: Mapping[str, Any]) -> jax.Array:
        """Evaluate the formula with :mod:`jax.numpy`.

        Args:
            env: maps each variable name to a scalar or array; arrays broadcast
                elementwise by NumPy rules (subject to ``jax_numpy_rank_promotion``; the
                test suite sets it to ``"raise"``, so pass equal-rank arrays or scalars).
                Integer/boolean inputs are promoted to floating point.  Extra keys are
                ignored.

        Returns:
            The value of the formula.  Invalid operations follow IEEE 754 (``1/0 = inf``,
            ``sqrt(-1) = nan``) rather than raising.

        Raises:
            FllError: if a variable of the formula is missing from ``env``.
        """
        values: dict[str, jax.Array] = {}
        for name in self.variables:
            if name not in env:
                raise FllError(f"unknown variable {name!r} in formula {self.text!r}")
            values[name] = _as_float_array(env[name])
        stack: list[Any] = []
        for instruction in self._ast:
            op = instruction[0]
            if op == "num":
                stack.append(instruction[1])
            elif op == "const":
                stack.append(_CONSTANTS[instruction[1]])
            elif op == "var":
                stack.append(values[instruction[1]])
            elif op == "unary":
                stack.append(_UNARY_OPERATORS[instruction[1]](stack.pop()))
            elif op == "binary":
                right = stack.pop()
                stack.append(_BINARY_OPERATORS[instruction[1]](stack.pop(), right))
            else:  # call
                name, arity = instruction[1], instruction[2]
                if arity == 1:
                    stack.append(_UNARY_FUNCTIONS[name](stack.pop()))
                else:
                    right = stack.pop()
                    stack.append(_BINARY_FUNCTIONS[name](stack.pop(), right))
        return _as_float_array(stack[0])

    def to_string(self) -> str:
        """Render the formula as canonical infix text.

        The text is compact: no whitespace except next to ``and``/``or`` where a name or
        number adjoins; parentheses only where precedence or associativity requires them;
        unary plus dropped; ``not`` written ``!``; numbers in their shortest exact form.
        Consequently the result is never longer than the original formula, and parsing
        it gives an expression with the same syntax tree.

        Returns:
            The canonical text; for example ``"-( x+1 )^2 + not y"`` renders as
            ``"-(x+1)^2+!y"``.
        """
        stack: list[tuple[str, int]] = []  # (text, precedence)
        for instruction in self._ast:
            op = instruction[0]
            if op == "num":
                stack.append((_format_number(instruction[1]), _PREC_ATOM))
            elif op in ("const", "var"):
                stack.append((instruction[1], _PREC_ATOM))
            elif op == "unary":
                operand, prec = stack.pop()
                own = _UNARY_PRECEDENCE[instruction[1]]
                if prec < own:
                    operand = f"({operand})"
                stack.append((f"{instruction[1]}{operand}", own))
            elif op == "binary":
                symbol = instruction[1]
                prec = _BINARY_PRECEDENCE[symbol]
                right, right_prec = stack.pop()
                left, left_prec = stack.pop()
                right_assoc = symbol in _RIGHT_ASSOCIATIVE
                if left_prec < prec or (left_prec == prec and right_assoc):
                    left = f"({left})"
                # A unary right operand needs no parentheses: in operand position a prefix
                # operator only captures what binds tighter than itself (e.g. "2^-x*3").
                if right_prec != _PREC_UNARY and (
                    right_prec < prec or (right_prec == prec and not right_assoc)
                ):
                    right = f"({right})"
                if symbol in ("and", "or"):  # spaces only where a name/number adjoins
                    before = " " if left[-1] in _WORD_CHARS else ""
                    after = " " if right[0] in _WORD_CHARS else ""
                    symbol = f"{before}{symbol}{after}"
                stack.append((f"{left}{symbol}{right}", prec))
            else:  # call
                arity = instruction[2]
                args = [stack.pop()[0] for _ in range(arity)][::-1]
                stack.append((f"{instruction[1]}({','.join(args)})", _PREC_ATOM))
        return stack[0][0]


def parse_expression(text: str) -> Expression:
    """Parse a fuzzylite ``Function`` formula without evaluating any Python code.

    Supported: decimal numbers (``1``, ``.5``, ``2.5E+2``), variables
    (``[A-Za-z_][A-Za-z0-9_.]*``), the constants ``pi`` and ``e``, the operators
    ``or and + - * / % ^`` (low to high precedence, ``^`` right associative), unary
    ``- + ! not`` (binding tighter than ``*`` but looser than ``^``), unary ``~``
    (negation binding tightest, as in fuzzylite), the constants ``inf`` and ``nan``,
    parentheses and the
    fuzzylite functions (``sin``, ``pow``, ``max``, ``gt``, ...).

    Args:
        text: the formula.

    Returns:
        The parsed :class:`Expression`.

    Raises:
        FllError: for any malformed formula: empty text, bad number, unexpected
            character, unknown function, wrong number of arguments, unbalanced
            parentheses, trailing tokens, more than ``MAX_LENGTH`` characters or
            nesting deeper than ``MAX_DEPTH``.

    Example:
        >>> expr = parse_expression("2 * sin(x) ^ 2 + max(y, 0.5)")
        >>> expr.variables
        ('x', 'y')
        >>> float(expr({"x": 0.0, "y": 0.25}))
        0.5
        >>> expr.to_string()
        '2*sin(x)^2+max(y,.5)'
    """
    if not isinstance(text, str):
        raise FllError(f"formula must be a string, got {type(text).__name__}")
    if len(text) > MAX_LENGTH:
        raise FllError(f"formula longer than {MAX_LENGTH} characters ({len(text)})")
    ast, variables = _parse(text)
    return Expression(text=text, variables=variables, _ast=ast)
