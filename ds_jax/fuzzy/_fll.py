"""Reader and writer of the fuzzylite Language (FLL), dialects 5.x and 6.x+.

The reader never evaluates text: numbers go through ``float``, Function formulas through
the parser of ``_expr``. Errors name the line and the token.

Path or text: an ``os.PathLike`` is always a path; a ``str`` is a path only when it has
no line break and names something that exists or ends in a known suffix (``.fll`` for
engines, ``.fld`` for data); any other ``str`` is the text itself. Files are read with a
size limit (``MAX_TEXT``, ``MAX_FLD_TEXT``) in chunks, so a device such as ``/dev/zero``
or an endless pipe is refused without reading it whole, and a file that is not FLL is
refused without quoting its content.
"""

from __future__ import annotations

import array
import errno
import math
import os

import numpy as np

from . import _terms
from ._errors import FllError
from ._expr import parse_expression
from ._norms import FUNCTION_NORMS, HEDGE_FUNCTION, HEDGES, SNORMS, TNORMS, formula
from ._structure import (
    Conclusion,
    EngineParams,
    InputVariable,
    Operator,
    OutputParams,
    OutputVariable,
    Proposition,
    Rule,
    RuleBlock,
    Structure,
    Term,
    VariableParams,
    check_semantics,
    uses_outputs,
)

MAX_VARIABLES = 1_000
MAX_TERMS = 10_000
MAX_RULES = 100_000
MAX_RESOLUTION = 10_000_000
MAX_TEXT = 50_000_000
MAX_PROPOSITIONS = 256  # per rule
MAX_HEDGES = 32  # per proposition or conclusion
MAX_RULE_LENGTH = 100_000  # characters of one rule
MAX_PARENS = 100
MAX_FLD_TEXT = 200_000_000  # bytes of an .fld file (about 20 million values)
FLL_SUFFIXES = (".fll",)
FLD_SUFFIXES = (".fld",)
DUPLICATE_TERMS = ("error", "first", "last")
_SECTIONS = ("Engine", "InputVariable", "OutputVariable", "RuleBlock")
_READ_CHUNK = 1 << 20

# term parameters that may be infinite, and with which sign: fuzzylite's open shoulders
# (the membership code gives them meaning); every other parameter must be finite
_INFINITE_OK = {("Triangle", 0): (-1,), ("Triangle", 2): (1,), ("Trapezoid", 0): (-1,),
                ("Trapezoid", 1): (-1,), ("Trapezoid", 2): (1,), ("Trapezoid", 3): (1,),
                ("Binary", 1): (-1, 1)}  # Binary's direction: only its sign counts

_DEFUZZ = ("Centroid", "Bisector", "MeanOfMaximum", "SmallestOfMaximum", "LargestOfMaximum",
           "WeightedAverage", "WeightedSum", "ExactCentroid", "CenterAverage")
_WEIGHTED_TYPES = ("TakagiSugeno", "Tsukamoto", "Automatic")
INTEGRAL_DEFUZZIFIERS = ("Centroid", "Bisector", "MeanOfMaximum", "SmallestOfMaximum",
                         "LargestOfMaximum", "ExactCentroid")  # need a finite range
_ACTIVATIONS = ("General", "First", "Last", "Highest", "Lowest", "Proportional", "Threshold")
COMPARATORS = ("<", "<=", "==", "!=", ">=", ">")  # of the Threshold activation
_RULE_WORDS = ("if", "is", "and", "or", "then", "with", "(", ")")


def _number(tok: str, line: int) -> float:
    t = tok.strip()
    low = t.lower()
    if low in ("nan", "-nan"):
        return math.nan
    if low in ("inf", "+inf", "infinity"):
        return math.inf
    if low in ("-inf", "-infinity"):
        return -math.inf
    try:
        if not t or any(c not in "0123456789+-.eE" for c in t):
            raise ValueError
        value = float(t)
    except ValueError:
        raise FllError("expected a number", line, tok) from None
    if math.isinf(value):  # a finite literal beyond float64, e.g. 1e999
        raise FllError("number out of the float64 range (write inf or -inf for an infinite "
                       "value where one is allowed)", line, tok)
    return value


def _bool(tok: str, line: int) -> bool:
    if tok == "true":
        return True
    if tok == "false":
        return False
    raise FllError("expected true or false", line, tok)


def read_text(path, limit: int, what: str = "file") -> str:
    """Text of the file ``path``, refusing what cannot be a small text file.

    The file is read in chunks of 1 MiB and at most ``limit + 1`` bytes are read, so a
    device or pipe without end (``/dev/zero``) is refused instead of exhausting memory.
    Invalid UTF-8 is replaced (U+FFFD).

    Args:
        path: str or os.PathLike.
        limit: the largest accepted size in bytes.
        what: what the file should be, for the messages (e.g. ``"FLL file"``).

    Raises:
        FileNotFoundError: nothing exists at ``path`` (``filename`` set).
        IsADirectoryError: ``path`` is a directory (``filename`` set).
        FllError: more than ``limit`` bytes, or NUL bytes (not a text file); the message
            names the file (and the line of the first NUL byte), never its content.
        OSError: other read errors (permissions), as raised by ``open``.
    """
    p = os.fspath(path)
    if not os.path.exists(p):
        raise FileNotFoundError(errno.ENOENT, f"{what} not found", p)
    if os.path.isdir(p):
        raise IsADirectoryError(errno.EISDIR, f"is a directory, not a {what}", p)
    data, newlines = bytearray(), 0
    with open(p, "rb") as fh:
        while len(data) <= limit:
            chunk = fh.read(min(_READ_CHUNK, limit + 1 - len(data)))
            if not chunk:
                break
            nul = chunk.find(b"\0")
            if nul >= 0:
                line = newlines + chunk.count(b"\n", 0, nul) + 1
                raise FllError(f"{p} is not a text file (a NUL byte on line {line}); a "
                               f"{what} is text")
            newlines += chunk.count(b"\n")
            data += chunk
    if len(data) > limit:
        raise FllError(f"{p} is larger than {limit:,} bytes, the limit for a {what}")
    return data.decode("utf-8", errors="replace")


def _is_path(path_or_text, suffixes) -> bool:
    """Whether ``path_or_text`` names a file (see the module docstring), else it is text."""
    if isinstance(path_or_text, os.PathLike):
        return True
    if isinstance(path_or_text, bytes | bytearray):
        raise TypeError("pass a str (text or path) or an os.PathLike, not bytes")
    if not isinstance(path_or_text, str):
        raise TypeError(f"expected a str (text or path) or an os.PathLike, got "
                        f"{type(path_or_text).__name__}")
    s = path_or_text
    if not s or "\n" in s or "\r" in s or "\0" in s:
        return False
    return s.lower().endswith(suffixes) or os.path.exists(s)


def _text_of(path_or_text) -> tuple[str, str]:
    """``(FLL text, where)`` from a path or the text itself; ``where`` names the source
    for messages (the path, or ``"the FLL text"``)."""
    if _is_path(path_or_text, FLL_SUFFIXES):
        path = os.fspath(path_or_text)
        return read_text(path, MAX_TEXT, "FLL file"), path
    if len(path_or_text) > MAX_TEXT:
        raise FllError(f"FLL text is longer than {MAX_TEXT} characters")
    return path_or_text, "the FLL text"


def detect_dialect(text: str) -> int:
    """5 for fuzzylite 5.x FLL (``accumulation:``, T-norm ``activation:``), else 6."""
    keys = set()
    for raw in text.splitlines():
        s = raw.split("#", 1)[0].strip()
        if ":" in s:
            k, _, v = s.partition(":")
            keys.add(k.strip())
            if k.strip() == "activation" and v.strip() in TNORMS:
                return 5
    if "implication" in keys or "aggregation" in keys:
        return 6
    if "accumulation" in keys:
        return 5
    return 6


class _Var:
    def __init__(self, name, line, output):
        self.name, self.line, self.output = name, line, output
        self.enabled, self.lock_range, self.lock_previous = True, False, False
        self.range = [-math.inf, math.inf]
        self.range_line = None
        self.terms: list = []  # (Term, params)
        self.term_lines: dict[str, int] = {}  # term name -> line of its first declaration
        self.formulas: list = []  # (term name, Expression, line) of Function terms
        self.aggregation = None
        self.defuzzifier = None
        self.resolution = None
        self.weighted_type = "Automatic"
        self.default = math.nan
        self.description = ""


class _Block:
    def __init__(self, name, line):
        self.name, self.line = name, line
        self.enabled = True
        self.conjunction = self.disjunction = self.implication = None
        self.activation = "General"
        self.activation_args: tuple = ()
        self.rules: list = []  # (text, line)
        self.description = ""


def _norm_value(tok, table, line, what):
    if tok in ("", "none"):
        return None
    head, _, rest = tok.partition(" ")
    fn_name = FUNCTION_NORMS[what]
    if head == fn_name:
        try:
            formula(rest.strip(), ("a", "b"))
        except FllError as e:
            raise FllError(f"in {fn_name}: {e.base}", line, e.token or head) from None
        except ValueError as e:
            raise FllError(f"{fn_name}: {e}", line, rest.strip() or head) from None
        return f"{fn_name} {rest.strip()}"
    if tok not in table:
        raise FllError(f"unknown {what}; expected one of {sorted(table)}, "
                       f"'{fn_name} <formula in a and b>' or none", line, head)
    return tok


def _activation(value, line):
    """``(name, args)`` of an ``activation:`` line of fuzzylite 6+ (pyfuzzylite 8's
    parameters: First/Last ``[rules threshold]``, Highest/Lowest ``[rules]``, Threshold
    ``[comparator threshold]``), with the defaults filled in."""
    parts = value.split()
    if not parts or parts[0] == "none":
        return "General", ()
    name, args = parts[0], parts[1:]
    if name not in _ACTIVATIONS:
        raise FllError(f"unknown activation method; expected one of {list(_ACTIVATIONS)}",
                       line, name)

    def rules(tok):
        n = _number(tok, line)
        if not math.isfinite(n) or n != int(n) or n < 0:
            raise FllError(f"{name}: the number of rules must be an integer >= 0", line, tok)
        return int(n)

    def level(tok):
        t = _number(tok, line)
        if math.isnan(t):
            raise FllError(f"{name}: the threshold must be a number", line, tok)
        return t

    if name in ("First", "Last"):
        if len(args) not in (0, 2):
            raise FllError(f"{name} takes two parameters (rules threshold) or none", line,
                           args[0])
        return name, (rules(args[0]), level(args[1])) if args else (1, 0.0)
    if name in ("Highest", "Lowest"):
        if len(args) > 1:
            raise FllError(f"{name} takes one parameter (rules) or none", line, args[1])
        return name, (rules(args[0]) if args else 1,)
    if name == "Threshold":
        if len(args) not in (0, 2):
            raise FllError("Threshold takes two parameters (comparator threshold) or none",
                           line, args[0])
        if args and args[0] not in COMPARATORS:
            raise FllError(f"Threshold comparator must be one of {list(COMPARATORS)}", line,
                           args[0])
        return name, (args[0], level(args[1])) if args else (">", 0.0)
    if args:
        raise FllError(f"{name} takes no parameters", line, args[0])
    return name, ()


def _hedge_line(value, line, hedges, variables_seen):
    """A ``hedge: NAME HedgeFunction <formula in x>`` line (ds_jax's FLL extension)."""
    parts = value.split(None, 2)
    if variables_seen:
        raise FllError("a 'hedge:' line belongs right after 'Engine:', before the variables",
                       line, "hedge")
    if len(parts) < 3 or parts[1] != HEDGE_FUNCTION:
        raise FllError(f"expected 'hedge: NAME {HEDGE_FUNCTION} <formula in x>'", line,
                       parts[1] if len(parts) > 1 else "hedge")
    name, text = parts[0], parts[2].strip()
    if name in HEDGES or name in _RULE_WORDS or any(n == name for n, _ in hedges):
        raise FllError("hedge name is taken (a built-in hedge, a rule keyword, or declared "
                       "twice)", line, name)
    try:
        formula(text, ("x",))
    except FllError as e:
        raise FllError(f"in hedge {name!r}: {e.base}", line, e.token or name) from None
    except ValueError as e:
        raise FllError(f"hedge {name!r}: {e}", line, text) from None
    hedges.append((name, text))


def parse_fll(path_or_text, default_resolution: int = 100, duplicate_terms: str = "error",
              semantics: str = "fuzzylite6"):
    """Parses FLL into ``(Structure, EngineParams)``. See ``load_fll``."""
    check_semantics(semantics)
    if (isinstance(default_resolution, bool) or not isinstance(default_resolution, int)
            or not 1 <= default_resolution <= MAX_RESOLUTION):
        raise ValueError(f"default_resolution must be an int in [1, {MAX_RESOLUTION}], "
                         f"got {default_resolution!r}")
    if duplicate_terms not in DUPLICATE_TERMS:
        raise ValueError(f"duplicate_terms must be one of {DUPLICATE_TERMS}, got "
                         f"{duplicate_terms!r}")
    text, where = _text_of(path_or_text)
    dialect = detect_dialect(text)
    name, description = "", ""
    inputs: list[_Var] = []
    outputs: list[_Var] = []
    var_lines: dict[str, tuple[int, bool]] = {}  # name -> (line, is an output)
    blocks: list[_Block] = []
    hedges: list = []  # (name, formula) of 'hedge:' lines
    current = None
    n_rules = 0
    first = True
    for ln, raw in enumerate(text.splitlines(), start=1):
        s = raw.split("#", 1)[0].strip()
        if not s:
            continue
        key, colon, value = s.partition(":")
        key, value = key.strip(), value.strip()
        if first:
            first = False
            if not colon or key not in _SECTIONS:  # never quote a foreign file's content
                raise FllError(f"{where} is not an FLL engine: the first non-comment line "
                               "should start with 'Engine:' (or 'InputVariable:', "
                               "'OutputVariable:', 'RuleBlock:')", ln)
        if not colon:
            raise FllError("expected 'key: value'", ln, s.split()[0])
        if key == "Engine":
            name, current = value, None
            continue
        if key in ("InputVariable", "OutputVariable"):
            if not value or len(value.split()) != 1:
                raise FllError(f"{key} needs one name", ln, value or key)
            if len(inputs) + len(outputs) >= MAX_VARIABLES:
                raise FllError(f"more than {MAX_VARIABLES} variables are not supported", ln, key)
            if value in var_lines:
                first_ln, first_out = var_lines[value]
                what = ("duplicate variable name" if first_out == (key == "OutputVariable")
                        else "a name is both an input and an output")
                raise FllError(f"{what} (first declared on line {first_ln}; variable names "
                               "must be unique)", ln, value)
            var_lines[value] = (ln, key == "OutputVariable")
            current = _Var(value, ln, key == "OutputVariable")
            (outputs if current.output else inputs).append(current)
            continue
        if key == "RuleBlock":
            current = _Block(value, ln)
            blocks.append(current)
            continue
        if key == "description":
            if current is None:
                description = value
            else:
                current.description = value
            continue
        if key == "hedge":  # no variable or block has this key
            _hedge_line(value, ln, hedges, bool(inputs or outputs or blocks))
            continue
        if current is None:
            raise FllError("this key belongs to a variable or rule block", ln, key)
        if isinstance(current, _Var):
            _var_key(current, key, value, ln, dialect, duplicate_terms)
        else:
            if key == "rule":
                n_rules += 1
                if n_rules > MAX_RULES:
                    raise FllError(f"more than {MAX_RULES} rules are not supported", ln, key)
                current.rules.append((value, ln))
            else:
                _block_key(current, key, value, ln, dialect)
    if first:
        raise FllError(f"{where} is not an FLL engine: it is empty or only comments")
    return _build(name, description, inputs, outputs, blocks, dialect, default_resolution,
                  duplicate_terms, semantics, hedges=tuple(hedges))


def _check_term_numbers(kname: str, tname: str, nums: list, ln: int):
    """NaN never; infinities only where ``_INFINITE_OK`` gives them a meaning."""
    for i, x in enumerate(nums):
        if math.isnan(x):
            raise FllError(f"term {tname!r} ({kname}) has a nan parameter (#{i + 1}); "
                           "term parameters must be numbers", ln, tname)
        if math.isinf(x) and (1 if x > 0 else -1) not in _INFINITE_OK.get((kname, i), ()):
            raise FllError(f"term {tname!r} ({kname}) has an infinite parameter (#{i + 1}); "
                           "only the outer vertices of Triangle (-inf first, inf last), "
                           "Trapezoid (-inf first two, inf last two) and the direction of "
                           "Binary may be infinite",
                           ln, tname)


def _var_key(v: _Var, key, value, ln, dialect, duplicate_terms="error"):
    if key == "enabled":
        v.enabled = _bool(value, ln)
    elif key == "range":
        parts = value.split()
        if len(parts) != 2:
            raise FllError("range needs two numbers", ln, value or key)
        lo, hi = _number(parts[0], ln), _number(parts[1], ln)
        if math.isnan(lo) or math.isnan(hi):
            raise FllError(f"range of variable {v.name!r} must be numbers, not nan", ln,
                           parts[0] if math.isnan(lo) else parts[1])
        if lo > hi:  # fuzzylite and pyfuzzylite 8 take it and then disagree (lock-range)
            raise FllError(f"range of variable {v.name!r} is reversed: minimum {lo!r} > "
                           f"maximum {hi!r}", ln, value)
        v.range = [lo, hi]
        v.range_line = ln
    elif key == "lock-range":
        v.lock_range = _bool(value, ln)
    elif key in ("lock-previous", "lock-valid") and v.output:
        v.lock_previous = _bool(value, ln)
    elif key == "default" and v.output:
        v.default = _number(value, ln)
    elif key in ("aggregation", "accumulation") and v.output:
        v.aggregation = _norm_value(value, SNORMS, ln, "S-norm")
    elif key == "defuzzifier" and v.output:
        parts = value.split()
        if not parts or parts[0] == "none":
            v.defuzzifier = None
            return
        if parts[0] not in _DEFUZZ:
            raise FllError(f"unknown defuzzifier; expected one of {list(_DEFUZZ)}", ln, parts[0])
        v.defuzzifier = parts[0]
        if len(parts) > 2:
            raise FllError("too many defuzzifier arguments", ln, parts[2])
        if len(parts) == 2:
            if parts[0] in ("WeightedAverage", "WeightedSum"):
                if parts[1] not in _WEIGHTED_TYPES:
                    raise FllError(f"unknown weighted type; expected {list(_WEIGHTED_TYPES)}",
                                   ln, parts[1])
                v.weighted_type = parts[1]
            else:
                r = _number(parts[1], ln)
                if not (r == int(r) if math.isfinite(r) else False) or not 1 <= r <= MAX_RESOLUTION:
                    raise FllError(f"resolution must be an integer in [1, {MAX_RESOLUTION}]",
                                   ln, parts[1])
                v.resolution = int(r)
    elif key == "term":
        if len(v.terms) >= MAX_TERMS:
            raise FllError(f"more than {MAX_TERMS} terms in one variable are not supported",
                           ln, key)
        parts = value.split(None, 2)
        if len(parts) < 2:
            raise FllError("term needs a name and a kind", ln, value or key)
        tname, kname = parts[0], parts[1]
        rest = parts[2] if len(parts) > 2 else ""
        if tname in v.term_lines and duplicate_terms == "error":
            raise FllError(
                f"duplicate term name {tname!r} in variable {v.name!r} (first on line "
                f"{v.term_lines[tname]}): fuzzylite 5-7 binds rules to the first such term, "
                "pyfuzzylite 8 to the last; rename one, or load with duplicate_terms='first' "
                "or 'last'", ln, tname)
        v.term_lines.setdefault(tname, ln)
        if kname not in _terms.KINDS:
            raise FllError(f"unknown term kind; expected one of {sorted(_terms.KINDS)}",
                           ln, kname)
        if kname == "Function":
            if not rest.strip():
                raise FllError("Function term needs a formula", ln, tname)
            try:
                expr = parse_expression(rest.strip())
            except FllError as e:
                raise FllError(f"in Function term {tname!r}: {e.base}", ln, e.token) from None
            v.terms.append((Term(tname, kname, expr), np.zeros((0,), np.float64)))
            v.formulas.append((tname, expr, ln))
            return
        nums = [_number(t, ln) for t in rest.split()]
        _check_term_numbers(kname, tname, nums, ln)
        try:
            p = _terms.check_params(kname, tname, nums)
        except ValueError as e:
            raise FllError(str(e), ln, tname) from None
        v.terms.append((Term(tname, kname), p))
    else:
        raise FllError(f"unknown key for {'an output' if v.output else 'an input'} variable",
                       ln, key)


def _block_key(b: _Block, key, value, ln, dialect):
    if key == "enabled":
        b.enabled = _bool(value, ln)
    elif key == "conjunction":
        b.conjunction = _norm_value(value, TNORMS, ln, "T-norm")
    elif key == "disjunction":
        b.disjunction = _norm_value(value, SNORMS, ln, "S-norm")
    elif key == "implication":
        b.implication = _norm_value(value, TNORMS, ln, "T-norm")
    elif key == "activation":
        if dialect == 5:
            b.implication = _norm_value(value, TNORMS, ln, "T-norm")
        else:
            b.activation, b.activation_args = _activation(value, ln)
    else:
        raise FllError("unknown key for a rule block", ln, key)


def _tokens(text: str) -> list[str]:
    return text.replace("(", " ( ").replace(")", " ) ").split()


class _RuleParser:
    """Parses one rule; ``inputs``/``outputs`` map a variable's name to its index, and
    each variable's ``term_index`` a term's name to its index (built once per engine)."""

    def __init__(self, text, ln, inputs, outputs, ivars, ovars, hedges=HEDGES):
        self.hedges = hedges
        self.toks = _tokens(text)
        self.i = 0
        self.n_props = 0
        self.ln = ln
        self.inputs, self.outputs = inputs, outputs
        self.ivars, self.ovars = ivars, ovars

    def peek(self):
        return self.toks[self.i] if self.i < len(self.toks) else None

    def take(self, what):
        t = self.peek()
        if t is None:
            raise FllError(f"rule ends early; expected {what}", self.ln, "<end>")
        self.i += 1
        return t

    def parse(self):
        if self.take("'if'") != "if":
            raise FllError("a rule starts with 'if'", self.ln, self.toks[0])
        ante = self.or_expr()
        t = self.take("'then'")
        if t != "then":
            raise FllError("expected 'and', 'or' or 'then'", self.ln, t)
        cons = [self.conclusion()]
        weight = 1.0
        while self.peek() is not None:
            t = self.take("'and' or 'with'")
            if t == "and":
                cons.append(self.conclusion())
            elif t == "with":
                tok = self.take("a weight")
                weight = _number(tok, self.ln)
                if not math.isfinite(weight):
                    raise FllError("a rule weight must be a finite number", self.ln, tok)
                if self.peek() is not None:
                    raise FllError("unexpected text after the weight", self.ln, self.peek())
            else:
                raise FllError("expected 'and' or 'with' in the consequent", self.ln, t)
        return ante, tuple(cons), weight

    def or_expr(self, depth=0):
        node = self.and_expr(depth)
        while self.peek() == "or":
            self.i += 1
            node = Operator("or", node, self.and_expr(depth))
        return node

    def and_expr(self, depth):
        node = self.atom(depth)
        while self.peek() == "and":
            self.i += 1
            node = Operator("and", node, self.atom(depth))
        return node

    def atom(self, depth):
        t = self.take("a proposition")
        if t == "(":
            if depth >= MAX_PARENS:
                raise FllError(f"parentheses nested deeper than {MAX_PARENS}", self.ln, t)
            node = self.or_expr(depth + 1)
            if self.take("')'") != ")":
                raise FllError("expected ')'", self.ln, self.toks[self.i - 1])
            return node
        self.n_props += 1
        if self.n_props > MAX_PROPOSITIONS:
            raise FllError(f"more than {MAX_PROPOSITIONS} propositions in one rule", self.ln, t)
        if t in self.inputs:
            out, var, vobj = False, self.inputs[t], self.ivars[self.inputs[t]]
        elif t in self.outputs:
            out, var, vobj = True, self.outputs[t], self.ovars[self.outputs[t]]
        else:
            raise FllError("unknown variable in antecedent", self.ln, t)
        hedges, term = self.is_hedges_term(vobj, allow_any=True)
        return Proposition(out, var, term, hedges)

    def is_hedges_term(self, vobj, allow_any):
        t = self.take("'is'")
        if t != "is":
            raise FllError("expected 'is'", self.ln, t)
        names = vobj.term_index
        hedges = []
        while True:
            t = self.take("a term")
            nxt = self.peek()
            ends = nxt in (None, "and", "or", "then", "with", ")")
            if t in names and (t not in self.hedges or ends):
                return tuple(hedges), names[t]
            if len(hedges) >= MAX_HEDGES:
                raise FllError(f"more than {MAX_HEDGES} hedges on one term", self.ln, t)
            if t in self.hedges:
                if t == "any":
                    if not allow_any:
                        raise FllError("'any' is not allowed in a consequent", self.ln, t)
                    hedges.append(t)
                    if ends:
                        return tuple(hedges), -1
                    continue
                hedges.append(t)
                continue
            raise FllError(f"unknown term of variable {vobj.name!r}", self.ln, t)

    def conclusion(self):
        t = self.take("an output variable")
        if t not in self.outputs:
            raise FllError("unknown output variable in consequent", self.ln, t)
        vobj = self.ovars[self.outputs[t]]
        hedges, term = self.is_hedges_term(vobj, allow_any=False)
        return Conclusion(self.outputs[t], term, hedges)


def fl8_refusal(out_vars, blocks):
    """``(output index, reason)`` of what pyfuzzylite 8 raises for while processing (so
    ds_jax refuses it when building), or None."""
    for o, v in enumerate(out_vars):
        if v.aggregation is None and v.defuzzifier in INTEGRAL_DEFUZZIFIERS and any(
                c.var == o for b in blocks for r in b.rules for c in r.consequents):
            return o, (f"output {v.name!r} has no aggregation but is defuzzified by "
                       f"{v.defuzzifier}: pyfuzzylite 8 raises for it (it triggers every "
                       "rule); give it an aggregation")
    return None


def _uses_op(node, op):
    if isinstance(node, Proposition):
        return False
    return node.op == op or _uses_op(node.left, op) or _uses_op(node.right, op)


def _build(name, description, inputs, outputs, blocks, dialect, default_resolution,
           duplicate_terms="error", semantics="fuzzylite6", *, hedges=()):
    """``(Structure, EngineParams)`` of parsed variables and blocks (``_Var``/``_Block``);
    the readers of other formats build through here too. ``hedges``: formula hedges
    ``(name, formula in x)`` the rules may use."""
    check_semantics(semantics)
    hedge_names = set(HEDGES) | {n for n, _ in hedges}
    # variable names are unique (checked where they are declared)
    for v in inputs + outputs:
        v.term_index = {}
        for k, (t, _) in enumerate(v.terms):
            if duplicate_terms == "last" or t.name not in v.term_index:
                v.term_index[t.name] = k
    in_index = {v.name: k for k, v in enumerate(inputs)}
    out_index = {v.name: k for k, v in enumerate(outputs)}
    for v in outputs:  # fuzzylite gives NaN for every input there: refuse at load
        if v.defuzzifier in INTEGRAL_DEFUZZIFIERS and not all(map(math.isfinite, v.range)):
            raise FllError(f"output {v.name!r} is defuzzified by {v.defuzzifier}, which "
                           f"integrates over its range, but the range is {v.range} (give a "
                           "finite 'range:')", v.range_line or v.line, v.name)
    known = {*in_index, *out_index, "x"}  # what a Function formula may read
    for v in inputs + outputs:
        for tname, expr, ln in v.formulas:
            unknown = [n for n in expr.variables if n not in known]
            if unknown:
                raise FllError(f"Function term {tname!r} reads {unknown[0]!r}, which is not a "
                               "variable of the engine (inputs, outputs or x)", ln, unknown[0])
    in_vars, in_params = [], []
    for v in inputs:
        in_vars.append(InputVariable(v.name, tuple(t for t, _ in v.terms), v.enabled,
                                     v.lock_range, v.description, semantics))
        in_params.append(VariableParams(np.asarray(v.range, np.float64),
                                        tuple(p for _, p in v.terms)))
    out_vars, out_params = [], []
    for v in outputs:
        res = v.resolution if v.resolution is not None else default_resolution
        out_vars.append(OutputVariable(v.name, tuple(t for t, _ in v.terms), v.enabled,
                                       v.lock_range, v.lock_previous, v.aggregation,
                                       v.defuzzifier, res, v.weighted_type, v.description,
                                       semantics))
        out_params.append(OutputParams(np.asarray(v.range, np.float64),
                                       np.asarray(v.default, np.float64),
                                       tuple(p for _, p in v.terms)))
    rb, weights = [], []
    for b in blocks:
        rules, w = [], []
        for text, ln in b.rules:
            if len(text) > MAX_RULE_LENGTH:
                raise FllError(f"rule longer than {MAX_RULE_LENGTH:,} characters", ln, "rule")
            ante, cons, weight = _RuleParser(text, ln, in_index, out_index, inputs,
                                             outputs, hedge_names).parse()
            if _uses_op(ante, "and") and b.conjunction is None:
                raise FllError("rule uses 'and' but the block's conjunction is none", ln, "and")
            if _uses_op(ante, "or") and b.disjunction is None:
                raise FllError("rule uses 'or' but the block's disjunction is none", ln, "or")
            if b.activation != "General" and uses_outputs(ante):
                raise FllError(f"activation {b.activation} with a rule that reads an output "
                               "variable is not supported (use General)", ln, "rule")
            rules.append(Rule(text, ante, cons))
            w.append(weight)
        rb.append(RuleBlock(b.name, tuple(rules), b.enabled, b.conjunction, b.disjunction,
                            b.implication, b.activation, b.description,
                            getattr(b, "activation_args", ())))
        weights.append(np.asarray(w, np.float64))
    why = fl8_refusal(out_vars, rb) if semantics == "fuzzylite8" else None
    if why:
        raise FllError(why[1], outputs[why[0]].line, outputs[why[0]].name)
    structure = Structure(name, tuple(in_vars), tuple(out_vars), tuple(rb), dialect, description,
                          semantics=semantics, hedges=tuple(hedges))
    params = EngineParams(tuple(in_params), tuple(out_params), tuple(weights))
    return structure, params


def _fmt(x: float) -> str:
    x = float(x)
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return repr(x)


def _ante_text(node, S: Structure, top=True) -> str:
    if isinstance(node, Proposition):
        var = S.outputs[node.var] if node.output else S.inputs[node.var]
        words = [var.name, "is", *node.hedges]
        if node.term >= 0:
            words.append(var.terms[node.term].name)
        return " ".join(words)
    left = _ante_text(node.left, S, False)
    right = _ante_text(node.right, S, False)
    s = f"{left} {node.op} {right}"
    return s if top else f"( {s} )"


def _rule_text(rule: Rule, S: Structure, weight: float) -> str:
    cons = " and ".join(" ".join([S.outputs[c.var].name, "is", *c.hedges,
                                  S.outputs[c.var].terms[c.term].name])
                        for c in rule.consequents)
    text = f"if {_ante_text(rule.antecedent, S)} then {cons}"
    if weight != 1.0:
        text += f" with {_fmt(weight)}"
    return text


def format_fll(structure: Structure, params: EngineParams, dialect: int | None = None) -> str:
    """FLL text of an engine (fuzzylite 6 dialect unless ``dialect=5``), full precision."""
    S, P = structure, params
    d = dialect or 6
    b = lambda v: "true" if v else "false"
    lines = [f"Engine: {S.name}"]
    if S.description:
        lines.append(f"description: {S.description}")
    for hname, text in S.hedges:  # ds_jax's extension (fuzzylite has no spelling for it)
        lines.append(f"hedge: {hname} {HEDGE_FUNCTION} {text}")

    def terms(var, vp):
        for t, p in zip(var.terms, vp.terms):
            if t.kind == "Function":
                lines.append(f"  term: {t.name} Function {t.expr.text}")
            else:
                arr = np.asarray(p, np.float64).tolist()
                k = _terms.KINDS[t.kind]
                if k.has_height and arr and arr[-1] == 1.0:
                    arr = arr[:-1]
                lines.append(f"  term: {t.name} {t.kind} " + " ".join(_fmt(a) for a in arr))

    for v, vp in zip(S.inputs, P.inputs):
        lines.append(f"InputVariable: {v.name}")
        if v.description:
            lines.append(f"  description: {v.description}")
        lines.append(f"  enabled: {b(v.enabled)}")
        lines.append(f"  range: {_fmt(vp.range[0])} {_fmt(vp.range[1])}")
        if d >= 6:
            lines.append(f"  lock-range: {b(v.lock_range)}")
        terms(v, vp)
    for v, vp in zip(S.outputs, P.outputs):
        lines.append(f"OutputVariable: {v.name}")
        if v.description:
            lines.append(f"  description: {v.description}")
        lines.append(f"  enabled: {b(v.enabled)}")
        lines.append(f"  range: {_fmt(vp.range[0])} {_fmt(vp.range[1])}")
        if d >= 6:
            lines.append(f"  lock-range: {b(v.lock_range)}")
        lines.append(f"  {'aggregation' if d >= 6 else 'accumulation'}: {v.aggregation or 'none'}")
        if v.defuzzifier is None:
            lines.append("  defuzzifier: none")
        elif v.defuzzifier in ("WeightedAverage", "WeightedSum"):
            lines.append(f"  defuzzifier: {v.defuzzifier} {v.weighted_type}")
        elif v.defuzzifier == "CenterAverage":
            lines.append("  defuzzifier: CenterAverage")
        else:
            lines.append(f"  defuzzifier: {v.defuzzifier} {v.resolution}")
        lines.append(f"  default: {_fmt(vp.default)}")
        lines.append(f"  lock-previous: {b(v.lock_previous)}")
        if d < 6:
            lines.append(f"  lock-range: {b(v.lock_range)}")
        terms(v, vp)
    for blk, w in zip(S.blocks, P.weights):
        lines.append(f"RuleBlock: {blk.name}")
        if blk.description:
            lines.append(f"  description: {blk.description}")
        lines.append(f"  enabled: {b(blk.enabled)}")
        lines.append(f"  conjunction: {blk.conjunction or 'none'}")
        lines.append(f"  disjunction: {blk.disjunction or 'none'}")
        if d >= 6:
            lines.append(f"  implication: {blk.implication or 'none'}")
            args = " ".join(_fmt(a) if isinstance(a, float) else str(a)
                            for a in blk.activation_args)
            lines.append(f"  activation: {blk.activation}" + (f" {args}" if args else ""))
        else:
            lines.append(f"  activation: {blk.implication or 'none'}")
        for rule, wt in zip(blk.rules, np.asarray(w, np.float64).tolist()):
            lines.append(f"  rule: {_rule_text(rule, S, wt)}")
    return "\n".join(lines) + "\n"


def _lines(text: str):
    """``text.splitlines()`` lazily, a block of about 1 MiB at a time (big .fld files)."""
    pos, n = 0, len(text)
    while pos < n:
        end = text.find("\n", min(pos + _READ_CHUNK, n - 1))
        end = n if end < 0 else end + 1
        yield from text[pos:end].splitlines()
        pos = end


_NUMBER_WORDS = ("nan", "-nan", "inf", "+inf", "-inf", "infinity", "-infinity")


def _looks_numeric(tok: str) -> bool:
    return tok.lower() in _NUMBER_WORDS or all(c in "0123456789+-.eE" for c in tok)


def read_fld(path_or_text) -> tuple[list[str], np.ndarray]:
    """Reads a fuzzylite ``.fld`` data file.

    Both layouts are understood: fuzzylite 6 (a header line of variable names, then rows)
    and 5.x (``#@InputVariable: X; @OutputVariable: Y;`` comment headers). A first line
    with a token that is not a number is the header; without one, every row must have
    the first row's number of columns.

    Args:
        path_or_text: an ``os.PathLike`` path; a ``str`` path (no line break, and the file
            exists or ends in ``.fld``); or the text itself (any other ``str``).

    Returns:
        ``(names, values)`` with values (n_rows, n_columns) float64; ``nan`` and ``inf``
        literals kept. No rows: (0, len(names)).

    Raises:
        FllError: a token that is not a number (line and token named), a row with the
            wrong number of columns, a number beyond float64 (``1e999``), a file larger
            than ``MAX_FLD_TEXT`` bytes or with NUL bytes.
        FileNotFoundError, IsADirectoryError: a path that is missing or a directory.
    """
    if _is_path(path_or_text, FLD_SUFFIXES):
        return parse_fld(read_text(os.fspath(path_or_text), MAX_FLD_TEXT, ".fld file"))
    if len(path_or_text) > MAX_FLD_TEXT:
        raise FllError(f".fld text is longer than {MAX_FLD_TEXT:,} characters")
    return parse_fld(path_or_text)


def parse_fld(text: str) -> tuple[list[str], np.ndarray]:
    """``read_fld`` of the text itself (never taken for a path)."""
    names: list[str] = []
    values = array.array("d")
    n_cols, n_rows, header_done = None, 0, False
    for ln, raw in enumerate(_lines(text), start=1):
        s = raw.strip()
        if not s:
            continue
        if s.startswith("#"):
            if not header_done and s.startswith("#@") and "Variable:" in s:
                for part in s[1:].split(";"):
                    part = part.strip()
                    if part.startswith("@") and ":" in part:
                        names.append(part.split(":", 1)[1].strip())
            continue
        toks = s.split()
        if not header_done:
            header_done = True
            if not names and not all(_looks_numeric(t) for t in toks):
                names = toks
                n_cols = len(names)
                continue
            if names:
                n_cols = len(names)
        if n_cols is None:
            n_cols = len(toks)
        if len(toks) != n_cols:
            what = (f"the header names {n_cols} columns" if names
                    else f"the first row has {n_cols}")
            raise FllError(f"a row of {len(toks)} value(s); {what}", ln)
        values.extend(_number(t, ln) for t in toks)
        n_rows += 1
    if n_cols is None:
        n_cols = len(names)
    # a view of the array's buffer (writable; it keeps the buffer alive): no copy
    return names, np.frombuffer(values, np.float64).reshape(n_rows, n_cols)
