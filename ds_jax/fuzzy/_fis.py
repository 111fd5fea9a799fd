"""Reader and writer of MATLAB Fuzzy Logic Toolbox ``.fis`` files.

The reader builds the same ``(Structure, EngineParams)`` as the FLL reader, through
``_fll._build``; rules are bound to terms by their index, as MATLAB does. The mapping of
membership types, methods and hedge codes is the one fuzzylite's FisImporter/FisExporter
define (fuzzylite C++, ``src/imex/Fis*.cpp``); docs/fuzzy.md tabulates it. MATLAB's
Sugeno meaning is kept: an output defuzzified by ``wtaver``/``wtsum`` is a weighted
average/sum of every rule's activation, whatever ``AggMethod`` says (``aggregation:
none`` in FLL terms).

Nothing is evaluated: numbers go through ``_fll._number``, ``function`` formulas through
the expression parser of ``_expr``. Errors are :class:`FllError` naming the file (or
"the .fis text"), the line and the token.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re

import numpy as np

from . import _fll, _terms
from ._errors import FllError
from ._expr import parse_expression
from ._structure import Conclusion, Operator, Proposition, Rule, Term, check_semantics

FIS_SUFFIXES = (".fis",)
MAX_TEXT = _fll.MAX_TEXT
DUPLICATE_TERMS = ("index", "first", "last", "error")
# default resolution of integral defuzzifiers: .fis has no resolution, so the reader
# takes fuzzylite's default of the semantics (fuzzylite 6: 100, fuzzylite C++ main and
# pyfuzzylite 8: 1000); MATLAB itself samples 101 points
DEFAULT_RESOLUTION = {"fuzzylite6": 100, "fuzzylite8": 1000}

TNORM_NAMES = {"min": "Minimum", "prod": "AlgebraicProduct",
               "bounded_difference": "BoundedDifference", "drastic_product": "DrasticProduct",
               "einstein_product": "EinsteinProduct", "hamacher_product": "HamacherProduct",
               "nilpotent_minimum": "NilpotentMinimum"}
SNORM_NAMES = {"max": "Maximum", "probor": "AlgebraicSum", "bounded_sum": "BoundedSum",
               "normalized_sum": "NormalizedSum", "drastic_sum": "DrasticSum",
               "einstein_sum": "EinsteinSum", "hamacher_sum": "HamacherSum",
               "nilpotent_maximum": "NilpotentMaximum", "sum": "UnboundedSum"}
DEFUZZIFIER_NAMES = {"centroid": "Centroid", "bisector": "Bisector", "mom": "MeanOfMaximum",
                     "som": "SmallestOfMaximum", "lom": "LargestOfMaximum",
                     "wtaver": "WeightedAverage", "wtsum": "WeightedSum"}
_WEIGHTED = ("WeightedAverage", "WeightedSum")

# .fis type -> (ds_jax kind, order: ds_jax parameter i is .fis parameter order[i]); None:
# the kind's own order, with an optional height (fuzzylite's extensions of the format)
MF_TYPES = {
    "trimf": ("Triangle", (0, 1, 2)),
    "trapmf": ("Trapezoid", (0, 1, 2, 3)),
    "gaussmf": ("Gaussian", (1, 0)),  # [sigma c]
    "gauss2mf": ("GaussianProduct", (1, 0, 3, 2)),  # [sigma1 c1 sigma2 c2]
    "gbellmf": ("Bell", (2, 0, 1)),  # [a b c]: width, slope, center
    "sigmf": ("Sigmoid", (1, 0)),  # [a c]: slope, inflection
    "dsigmf": ("SigmoidDifference", (1, 0, 2, 3)),  # [a1 c1 a2 c2]
    "psigmf": ("SigmoidProduct", (1, 0, 2, 3)),
    "zmf": ("ZShape", (0, 1)),
    "smf": ("SShape", (0, 1)),
    "pimf": ("PiShape", (0, 1, 2, 3)),
    "constant": ("Constant", (0,)),
    "linear": ("Linear", None),
    "binarymf": ("Binary", None),
    "concavemf": ("Concave", None),
    "cosinemf": ("Cosine", None),
    "discretemf": ("Discrete", None),
    "function": ("Function", None),
    "rampmf": ("Ramp", None),
    "rectmf": ("Rectangle", None),
    "spikemf": ("Spike", None),
}
# fractional part of a rule code -> hedges (fuzzylite's FisImporter; .fis of MATLAB has none)
HEDGE_CODES = {0.01: ("seldom",), 0.05: ("somewhat",), 0.2: ("very",), 0.3: ("extremely",),
               0.4: ("very", "very"), 0.99: ("any",)}
_TOL = 1e-6  # fuzzylite's Op::isEq tolerance, used for the codes

# quotes optional, as fuzzylite reads them (its exporter writes 'binarymf,[...] unclosed)
_MF = re.compile(r"^'?([^':]*)'?\s*:\s*'?([^',]*)'?\s*,\s*\[(.*)\]$")
_RULE = re.compile(r"^([^,]*),([^(:]*)\(([^)]*)\)\s*:\s*(\S+)$")
_SECTION = re.compile(r"^\[(System|Input(\d+)|Output(\d+)|Rules)\]$")
_NUM_SPLIT = re.compile(r"[\s,;]+")
# DisableStructuralChecks: an editing flag newer MATLAB writes (no effect on inference)
_SYSTEM_KEYS = ("Name", "Type", "Version", "NumInputs", "NumOutputs", "NumRules", "AndMethod",
                "OrMethod", "ImpMethod", "AggMethod", "DefuzzMethod", "DisableStructuralChecks")
_TYPES = ("mamdani", "sugeno", "tsukamoto", "inverse tsukamoto", "hybrid", "unknown", "")


def valid_name(name: str) -> str:
    """A name as fuzzylite's importers make it (``Op::validName``): only ASCII letters,
    digits, ``_`` and ``.`` kept; ``_`` when nothing is left."""
    kept = "".join(c for c in name if c in "_." or (c.isascii() and c.isalnum()))
    return kept or "_"


def _strip_comment(raw: str) -> str:
    """The line without its comment: from ``%``, ``#`` or ``//`` outside quotes and
    brackets (a ``function`` formula may hold ``%``)."""
    quote, depth = False, 0
    for i, c in enumerate(raw):
        if c == "'":
            quote = not quote
        elif quote:
            continue
        elif c == "[":
            depth += 1
        elif c == "]":
            depth = max(0, depth - 1)
        elif depth == 0 and (c in "%#" or raw.startswith("//", i)):
            return raw[:i].strip()
    return raw.strip()


def _unquote(value: str, ln: int) -> str:
    v = value.strip()
    if v.startswith("'"):
        if len(v) < 2 or not v.endswith("'") or "'" in v[1:-1]:
            raise FllError("expected a quoted string 'like this'", ln, v)
        return v[1:-1]
    return v


def _text_of(path_or_text) -> tuple[str, str]:
    if _fll._is_path(path_or_text, FIS_SUFFIXES):
        path = os.fspath(path_or_text)
        return _fll.read_text(path, MAX_TEXT, ".fis file"), path
    if len(path_or_text) > MAX_TEXT:
        raise FllError(f".fis text is longer than {MAX_TEXT} characters")
    return path_or_text, "the .fis text"


class _Section:
    def __init__(self, kind, number, line):
        self.kind, self.number, self.line = kind, number, line
        self.items: list = []  # (key, value, line)


def _sections(text: str, where: str) -> list[_Section]:
    out: list[_Section] = []
    for ln, raw in enumerate(text.splitlines(), start=1):
        s = _strip_comment(raw)
        if not s:
            continue
        if s.startswith("["):
            m = _SECTION.match(s.replace(" ", ""))
            if m is None:
                if not out:  # never quote a foreign file's content
                    raise FllError(f"{where} is not a .fis file: the first non-comment line "
                                   "should be [System]", ln)
                raise FllError("unknown section; expected [System], [InputN], [OutputN] or "
                               "[Rules]", ln, s)
            kind = m.group(1).rstrip("0123456789")
            number = int(m.group(2) or m.group(3) or 0)
            out.append(_Section(kind, number, ln))
            continue
        if not out:
            raise FllError(f"{where} is not a .fis file: the first non-comment line should "
                           "be [System]", ln)
        sec = out[-1]
        if sec.kind == "Rules":
            sec.items.append((None, s, ln))
            continue
        key, eq, value = s.partition("=")
        if not eq:
            raise FllError(f"expected Key=value in [{sec.kind}"
                           f"{sec.number or ''}]", ln, s.split()[0])
        sec.items.append((key.strip(), value.strip(), ln))
    if not out:
        raise FllError(f"{where} is not a .fis file: it is empty or only comments")
    return out


def _method(value, table, ln, what):
    v = _unquote(value, ln)
    if v == "":
        return None
    if v in table:
        return table[v]
    if v in table.values():  # fuzzylite writes the class name of what MATLAB cannot name
        return v
    raise FllError(f"unknown {what}; expected one of {sorted(table)} (custom MATLAB "
                   "functions cannot be read)", ln, v)


def _range(value, ln, name):
    v = value.strip()
    if not (v.startswith("[") and v.endswith("]")):
        raise FllError("expected Range=[minimum maximum]", ln, v)
    parts = [t for t in _NUM_SPLIT.split(v[1:-1].strip()) if t]
    if len(parts) != 2:
        raise FllError("Range needs two numbers", ln, v)
    lo, hi = (_fll._number(t, ln) for t in parts)
    if math.isnan(lo) or math.isnan(hi):
        raise FllError(f"range of variable {name!r} must be numbers, not nan", ln, v)
    if lo > hi:
        raise FllError(f"range of variable {name!r} is reversed: minimum {lo!r} > maximum "
                       f"{hi!r}", ln, v)
    return [lo, hi]


def _flag(value, ln) -> bool:
    x = _fll._number(value, ln)
    if x not in (0.0, 1.0):
        raise FllError("expected 0 or 1", ln, value)
    return x == 1.0


def _term(value, ln, n_inputs, var):
    m = _MF.match(value.strip())
    if m is None:
        raise FllError("expected MFk='name':'type',[parameters]", ln, value)
    tname, mtype, body = valid_name(m.group(1)), m.group(2).strip(), m.group(3).strip()
    if mtype not in MF_TYPES or MF_TYPES[mtype][0] not in _terms.KINDS:
        known = sorted(t for t, (k, _) in MF_TYPES.items() if k in _terms.KINDS)
        raise FllError(f"unknown membership type; expected one of {known} (custom MATLAB "
                       "functions cannot be read)", ln, mtype)
    kind, order = MF_TYPES[mtype]
    if kind == "Function":
        if not body:
            raise FllError(f"function term {tname!r} needs a formula", ln, tname)
        try:
            expr = parse_expression(body)
        except FllError as e:
            raise FllError(f"in function term {tname!r}: {e.base}", ln, e.token) from None
        var.formulas.append((tname, expr, ln))
        return Term(tname, kind, expr), np.zeros((0,), np.float64)
    nums = [_fll._number(t, ln) for t in _NUM_SPLIT.split(body) if t]
    if order is not None:
        n = len(order)
        extra = nums[n:]
        if len(nums) < n or any(x != 0.0 for x in extra):
            raise FllError(f"{mtype} term {tname!r} expects {n} parameter(s), got "
                           f"{len(nums)} (only MATLAB's zero padding may follow)", ln, tname)
        nums = [nums[i] for i in order]
    elif kind == "Linear" and len(nums) not in (n_inputs, n_inputs + 1):
        raise FllError(f"linear term {tname!r} needs {n_inputs + 1} coefficients (one per "
                       f"input, then the constant), got {len(nums)}", ln, tname)
    _fll._check_term_numbers(kind, tname, nums, ln)
    try:
        p = _terms.check_params(kind, tname, nums)
    except ValueError as e:
        raise FllError(str(e), ln, tname) from None
    return Term(tname, kind), p


def _variable(sec: _Section, position: int, n_inputs: int):
    output = sec.kind == "Output"
    if sec.number != position:
        raise FllError(f"[{sec.kind}{sec.number}] out of order: expected "
                       f"[{sec.kind}{position}]", sec.line, f"{sec.kind}{sec.number}")
    v = _fll._Var(f"{sec.kind.lower()}{position}", sec.line, output)
    n_mf = 0
    for key, value, ln in sec.items:
        if key == "Name":
            v.name = valid_name(_unquote(value, ln))
        elif key == "Range":
            v.range, v.range_line = _range(value, ln, v.name), ln
        elif key == "NumMFs":
            _fll._number(value, ln)  # redundant (fuzzylite ignores it; so does this reader)
        elif key.startswith("MF") and key[2:].isdigit():
            n_mf += 1  # in the order of the file, as fuzzylite (MATLAB files repeat keys)
            if n_mf > _fll.MAX_TERMS:
                raise FllError(f"more than {_fll.MAX_TERMS} terms in one variable are not "
                               "supported", ln, key)
            v.terms.append(_term(value, ln, n_inputs, v))
        elif key == "Enabled":  # fuzzylite's extensions of the format
            v.enabled = _flag(value, ln)
        elif output and key == "Default":
            v.default = _fll._number(value, ln)
        elif output and key == "LockPrevious":
            v.lock_previous = _flag(value, ln)
        elif output and key == "LockRange":
            v.lock_range = _flag(value, ln)
        else:
            raise FllError(f"unknown key in [{sec.kind}{sec.number}]", ln, key)
    return v


def _code(tok, ln, var, output):
    """``(term index or -1, hedges)`` of one rule code; None for 0 (don't care)."""
    code = _fll._number(tok, ln)
    if not math.isfinite(code):
        raise FllError("a rule code must be a finite number", ln, tok)
    if abs(code) < _TOL:
        return None
    index = math.floor(abs(code)) - 1
    frac = math.fmod(abs(code), 1.0)
    hedges: tuple = ("not",) if code < 0 else ()
    if abs(frac) > _TOL:
        match = [h for c, h in HEDGE_CODES.items() if abs(frac - c) < _TOL]
        if not match:
            raise FllError(f"no hedge has the code .{str(round(frac, 6))[2:]} (fuzzylite's: "
                           ".01 seldom, .05 somewhat, .2 very, .3 extremely, .4 very very, "
                           ".99 any)", ln, tok)
        hedges += match[0]
    if index >= len(var.terms):
        raise FllError(f"rule code {tok} names term #{index + 1} of variable {var.name!r}, "
                       f"which has {len(var.terms)}", ln, tok)
    if index < 0 and hedges[-1:] != ("any",):
        raise FllError("a rule code below 1 names no term", ln, tok)
    if output and "any" in hedges:
        raise FllError("'any' (.99) is not allowed in a consequent", ln, tok)
    return (-1 if index < 0 else index), hedges


def _words(var, term, hedges):
    return " ".join([var.name, "is", *hedges] + ([var.terms[term][0].name] if term >= 0 else []))


def _rule(text, ln, inputs, outputs, term_of):
    m = _RULE.match(text)
    if m is None:
        raise FllError("expected a rule row 'inputs, outputs (weight) : connection'", ln,
                       text)
    ins, outs = m.group(1).split(), m.group(2).split()
    for toks, vs, what in ((ins, inputs, "input"), (outs, outputs, "output")):
        if len(toks) != len(vs):
            raise FllError(f"a rule needs {len(vs)} {what} code(s), one per {what} variable; "
                           f"got {len(toks)}", ln, " ".join(toks) or text)
    weight = _fll._number(m.group(3), ln)
    if not math.isfinite(weight):
        raise FllError("a rule weight must be a finite number", ln, m.group(3))
    conn = m.group(4)
    if conn not in ("1", "2", "1.0", "2.0"):
        raise FllError("the connection must be 1 (and) or 2 (or)", ln, conn)
    op = "and" if conn.startswith("1") else "or"
    props, words = [], []
    for k, (tok, v) in enumerate(zip(ins, inputs)):
        c = _code(tok, ln, v, False)
        if c is not None:
            props.append(Proposition(False, k, term_of(v, c[0]), c[1]))
            words.append(_words(v, term_of(v, c[0]), c[1]))
    cons, cwords = [], []
    for k, (tok, v) in enumerate(zip(outs, outputs)):
        c = _code(tok, ln, v, True)
        if c is not None:
            cons.append(Conclusion(k, term_of(v, c[0]), c[1]))
            cwords.append(_words(v, term_of(v, c[0]), c[1]))
    if not props:
        raise FllError("a rule needs at least one input code other than 0", ln, text)
    if not cons:
        raise FllError("a rule needs at least one output code other than 0", ln, text)
    ante = props[0]
    for p in props[1:]:
        ante = Operator(op, ante, p)
    rule_text = f"if {f' {op} '.join(words)} then {' and '.join(cwords)}"
    if weight != 1.0:
        rule_text += f" with {_fll._fmt(weight)}"
    return Rule(rule_text, ante, tuple(cons)), weight, (op if len(props) > 1 else None)


def parse_fis(path_or_text, default_resolution=None, duplicate_terms="index",
              semantics="fuzzylite6"):
    """Parses ``.fis`` into ``(Structure, EngineParams)``. See :func:`load_fis`."""
    check_semantics(semantics)
    if default_resolution is None:
        default_resolution = DEFAULT_RESOLUTION[semantics]
    if duplicate_terms not in DUPLICATE_TERMS:
        raise ValueError(f"duplicate_terms must be one of {DUPLICATE_TERMS}, got "
                         f"{duplicate_terms!r}")
    text, where = _text_of(path_or_text)
    try:
        return _parse(text, where, default_resolution, duplicate_terms, semantics)
    except FllError as e:
        if where == "the .fis text" or e.base.startswith(where):
            raise
        raise FllError(f"{where}: {e.base}", e.line, e.token) from None


def _parse(text, where, default_resolution, duplicate_terms, semantics):
    if (isinstance(default_resolution, bool) or not isinstance(default_resolution, int)
            or not 1 <= default_resolution <= _fll.MAX_RESOLUTION):
        raise ValueError(f"default_resolution must be an int in [1, {_fll.MAX_RESOLUTION}], "
                         f"got {default_resolution!r}")
    sections = _sections(text, where)
    if sections[0].kind != "System":
        raise FllError(f"{where} is not a .fis file: the first section should be [System]",
                       sections[0].line)
    system: dict = {}
    for key, value, ln in sections[0].items:
        if key not in _SYSTEM_KEYS:
            raise FllError(f"unknown key in [System]; expected one of {list(_SYSTEM_KEYS)}",
                           ln, key)
        system[key] = (value, ln)
    inputs, outputs, rule_rows = [], [], None
    names: dict = {}
    for sec in sections[1:]:
        if sec.kind == "System":
            raise FllError("a second [System] section", sec.line, "[System]")
        if sec.kind == "Rules":
            if rule_rows is not None:
                raise FllError("a second [Rules] section", sec.line, "[Rules]")
            rule_rows = sec.items
            continue
        if rule_rows is not None:
            raise FllError("variables must come before [Rules]", sec.line, sec.kind)
        group = inputs if sec.kind == "Input" else outputs
        if len(inputs) + len(outputs) >= _fll.MAX_VARIABLES:
            raise FllError(f"more than {_fll.MAX_VARIABLES} variables are not supported",
                           sec.line, sec.kind)
        if sec.kind == "Input" and outputs:
            raise FllError("[InputN] sections must come before the [OutputN] ones",
                           sec.line, f"Input{sec.number}")
        v = _variable(sec, len(group) + 1, len(inputs))
        if v.name in names:
            raise FllError(f"variable name {v.name!r} already used (line {names[v.name]}); "
                           "names must be unique after fuzzylite's clean-up (letters, "
                           "digits, _ and . kept)", v.line, v.name)
        names[v.name] = v.line
        group.append(v)
    _methods(system, outputs, default_resolution)
    and_m = system.get("AndMethod")
    or_m = system.get("OrMethod")
    imp_m = system.get("ImpMethod")
    block = _fll._Block("", sections[0].line)
    block.conjunction = _method(and_m[0], TNORM_NAMES, and_m[1], "AndMethod") if and_m else None
    block.disjunction = _method(or_m[0], SNORM_NAMES, or_m[1], "OrMethod") if or_m else None
    block.implication = _method(imp_m[0], TNORM_NAMES, imp_m[1], "ImpMethod") if imp_m else None
    for v in inputs + outputs:
        seen: dict = {}
        for t, _ in v.terms:
            seen[t.name] = seen.get(t.name, 0) + 1
        dup = [n for n, c in seen.items() if c > 1]
        if dup and duplicate_terms == "error":
            raise FllError(f"variable {v.name!r} has two terms named {dup[0]!r}: load with "
                           "duplicate_terms='index' (MATLAB: rules name terms by position) "
                           "or 'first' (fuzzylite C++)", v.line, dup[0])

    def term_of(v, k):  # how a rule's term index binds (duplicate names)
        if k < 0 or duplicate_terms in ("index", "error"):
            return k
        name = v.terms[k][0].name
        hits = [j for j, (t, _) in enumerate(v.terms) if t.name == name]
        return hits[0] if duplicate_terms == "first" else hits[-1]

    rules, weights = [], []
    for _, row, ln in rule_rows or ():
        if len(rules) >= _fll.MAX_RULES:
            raise FllError(f"more than {_fll.MAX_RULES} rules are not supported", ln, row)
        rule, w, op = _rule(row, ln, inputs, outputs, term_of)
        if op == "and" and block.conjunction is None:
            raise FllError("rule connects with 1 (and) but AndMethod is empty", ln, row)
        if op == "or" and block.disjunction is None:
            raise FllError("rule connects with 2 (or) but OrMethod is empty", ln, row)
        rules.append(rule)
        weights.append(w)
    name = _unquote(system["Name"][0], system["Name"][1]) if "Name" in system else ""
    structure, params = _fll._build(name, "", inputs, outputs, [block], 6,
                                    default_resolution, "first", semantics)
    rb = dataclasses.replace(structure.blocks[0], rules=tuple(rules))
    structure = dataclasses.replace(structure, blocks=(rb,))
    params = params._replace(weights=(np.asarray(weights, np.float64),))
    return structure, params


def _methods(system, outputs, resolution):
    """Sets every output's aggregation and defuzzifier from [System]."""
    kind = _unquote(*system["Type"]).lower() if "Type" in system else ""
    if kind not in _TYPES:
        raise FllError(f"unknown Type; expected one of {list(_TYPES[:3])} (type-2 systems "
                       "cannot be read)", system["Type"][1], kind)
    defuzz = None
    if "DefuzzMethod" in system:
        value, ln = system["DefuzzMethod"]
        defuzz = _method(value, DEFUZZIFIER_NAMES, ln, "DefuzzMethod")
    agg = None
    if "AggMethod" in system:
        agg = _method(system["AggMethod"][0], SNORM_NAMES, system["AggMethod"][1], "AggMethod")
    if outputs and defuzz is None:
        raise FllError("[System] needs a DefuzzMethod for the outputs",
                       system.get("DefuzzMethod", ("", None))[1], "DefuzzMethod")
    for v in outputs:
        v.defuzzifier = defuzz
        v.resolution = resolution
        # MATLAB's Sugeno: a weighted average (sum) of every rule, whatever AggMethod says
        v.aggregation = None if defuzz in _WEIGHTED else agg


# --------------------------------------------------------------------------- writer

_TYPE_OF_KIND = {kind: t for t, (kind, _) in MF_TYPES.items()}
_TNORM_FIS = {v: k for k, v in TNORM_NAMES.items()}
_SNORM_FIS = {v: k for k, v in SNORM_NAMES.items()}
_DEFUZZ_FIS = {v: k for k, v in DEFUZZIFIER_NAMES.items()}
_CODE_OF_HEDGES = {h: c for c, h in HEDGE_CODES.items()}


def _refuse(what: str):
    raise ValueError(f"write_fis: {what}")


def _fis_num(x) -> str:
    return _fll._fmt(float(x))


def _fis_term(var, term, p, n_inputs) -> str:
    kind = term.kind
    if kind not in _TYPE_OF_KIND:
        _refuse(f"term {term.name!r} of {var.name!r} is a {kind}, which .fis cannot hold "
                f"(types: {sorted(_TYPE_OF_KIND)})")
    mtype = _TYPE_OF_KIND[kind]
    order = MF_TYPES[mtype][1]
    if kind == "Function":
        text = term.expr.text
        if any(c in text for c in "[]'\n"):
            _refuse(f"the formula of term {term.name!r} of {var.name!r} holds [, ] or a quote")
        return f"'{term.name}':'function',[{text}]"
    vals = np.asarray(p, np.float64).tolist()
    k = _terms.KINDS[kind]
    if k.has_height:
        if vals[-1] != 1.0:
            _refuse(f"term {term.name!r} of {var.name!r} has height {vals[-1]!r}; .fis "
                    "terms have none (height 1)")
        vals = vals[:-1]
    if order is not None:
        fis = [0.0] * len(order)
        for i, j in enumerate(order):
            fis[j] = vals[i]
        vals = fis
    elif kind == "Linear" and len(vals) not in (n_inputs, n_inputs + 1):
        _refuse(f"linear term {term.name!r} of {var.name!r} has {len(vals)} coefficients "
                f"for {n_inputs} inputs")
    return f"'{term.name}':'{mtype}',[{' '.join(_fis_num(x) for x in vals)}]"


def _same(values, what):
    vals = sorted({v for v in values}, key=str)
    if len(vals) > 1:
        _refuse(f"{what} differ ({vals}); .fis has one for the whole system")
    return vals[0] if vals else None


def _hedge_code(hedges, where) -> tuple[int, float]:
    sign = 1
    hs = tuple(hedges)
    if hs[:1] == ("not",):
        sign, hs = -1, hs[1:]
    if not hs:
        return sign, 0.0
    if hs not in _CODE_OF_HEDGES:
        _refuse(f"{where}: hedges {list(hedges)} have no .fis code (.fis holds 'not' "
                "first, then one of: seldom, somewhat, very, extremely, very very, any)")
    return sign, _CODE_OF_HEDGES[hs]


def _flatten(node, ops, props):
    if isinstance(node, Proposition):
        props.append(node)
    else:
        ops.add(node.op)
        _flatten(node.left, ops, props)
        _flatten(node.right, ops, props)


def _code_text(sign, index, frac) -> str:
    x = index + frac
    s = repr(float(x)) if frac else str(index)
    return ("-" if sign < 0 else "") + s


def _fis_rule(rule, weight, S, k) -> tuple[str, str | None]:
    ops, props = set(), []
    _flatten(rule.antecedent, ops, props)
    where = f"rule {k + 1} ({rule.text!r})"
    if len(ops) > 1:
        _refuse(f"{where} mixes 'and' and 'or'; a .fis rule has one connection")
    ins = ["0"] * len(S.inputs)
    for p in props:
        if p.output:
            _refuse(f"{where} reads output {S.outputs[p.var].name!r} (a chained output); "
                    ".fis rules read inputs only")
        if ins[p.var] != "0":
            _refuse(f"{where} reads input {S.inputs[p.var].name!r} twice; .fis has one code "
                    "per input")
        sign, frac = _hedge_code(p.hedges, where)
        ins[p.var] = _code_text(sign, p.term + 1, frac)
    outs = ["0"] * len(S.outputs)
    for c in rule.consequents:
        if outs[c.var] != "0":
            _refuse(f"{where} concludes output {S.outputs[c.var].name!r} twice")
        sign, frac = _hedge_code(c.hedges, where)
        outs[c.var] = _code_text(sign, c.term + 1, frac)
    op = next(iter(ops)) if ops else None
    conn = "2" if op == "or" else "1"
    return f"{' '.join(ins)}, {' '.join(outs)} ({_fis_num(weight)}) : {conn}", op


def format_fis(structure, params) -> str:
    """``.fis`` text of an engine; ValueError naming what ``.fis`` cannot hold."""
    S, P = structure, params
    for v in (*S.inputs, *S.outputs):
        if valid_name(v.name) != v.name:
            _refuse(f"variable name {v.name!r} would change on reading (.fis names keep "
                    "only letters, digits, _ and .)")
        for t in v.terms:
            if valid_name(t.name) != t.name:
                _refuse(f"term name {t.name!r} of {v.name!r} would change on reading")
        if not v.enabled:
            _refuse(f"variable {v.name!r} is disabled")
        if v.lock_range:
            _refuse(f"variable {v.name!r} locks its value in range (lock-range)")
    for v in S.outputs:
        if v.lock_previous:
            _refuse(f"output {v.name!r} locks its previous value (lock-previous)")
        if v.defuzzifier not in _DEFUZZ_FIS:
            _refuse(f"output {v.name!r} is defuzzified by {v.defuzzifier}; .fis holds "
                    f"{sorted(_DEFUZZ_FIS)}")
    blocks = [(b, w) for b, w in zip(S.blocks, P.weights) if b.enabled]
    for b, _ in blocks:
        if b.activation != "General":
            _refuse(f"rule block {b.name!r} uses activation {b.activation}; .fis activates "
                    "every rule (General)")
    defuzz = _same([v.defuzzifier for v in S.outputs], "the outputs' defuzzifiers")
    integral = defuzz is not None and defuzz not in _WEIGHTED
    if integral:
        _same([v.resolution for v in S.outputs], "the outputs' resolutions")
        agg = _same([v.aggregation for v in S.outputs], "the outputs' aggregations")
        if agg is None:
            _refuse(f"the outputs are defuzzified by {defuzz} without aggregation; .fis "
                    "needs an AggMethod")
    else:
        for v in S.outputs:
            if v.aggregation not in (None, "UnboundedSum") and S.semantics == "fuzzylite8":
                _refuse(f"output {v.name!r} groups its activations by {v.aggregation} "
                        f"before {v.defuzzifier} (fuzzylite 8); .fis weights every rule")
            kinds = {t.kind in ("Constant", "Linear", "Function") for t in v.terms}
            if len(kinds) > 1:
                _refuse(f"output {v.name!r} mixes Takagi-Sugeno and Tsukamoto terms")
            auto = "TakagiSugeno" if kinds == {True} else "Tsukamoto"
            if v.weighted_type not in ("Automatic", auto):
                _refuse(f"output {v.name!r} is weighted as {v.weighted_type} but its terms "
                        f"are {auto}'s")
        agg = None
    conj = _same([b.conjunction for b, _ in blocks if b.conjunction], "the conjunctions")
    disj = _same([b.disjunction for b, _ in blocks if b.disjunction], "the disjunctions")
    imp = _same([b.implication for b, _ in blocks if b.implication], "the implications")
    if integral and any(b.implication is None for b, _ in blocks):
        _refuse("a rule block has no implication; .fis needs an ImpMethod")
    for name, table, what in ((conj, _TNORM_FIS, "conjunction"),
                              (disj, _SNORM_FIS, "disjunction"),
                              (imp, _TNORM_FIS, "implication"), (agg, _SNORM_FIS,
                                                                 "aggregation")):
        if name is not None and name not in table:
            _refuse(f"the {what} {name} has no .fis name (.fis holds {sorted(table)})")
    rows = []
    for b, w in blocks:
        for rule, wt in zip(b.rules, np.asarray(w, np.float64).tolist()):
            row, op = _fis_rule(rule, wt, S, len(rows))
            if (op == "and" and b.conjunction is None) or (op == "or" and b.disjunction is None):
                _refuse(f"rule {len(rows) + 1} uses '{op}', which its block does not define")
            rows.append(row)
    if not integral:
        tsk = all(t.kind in ("Constant", "Linear", "Function") for v in S.outputs
                  for t in v.terms)
        ftype = "sugeno" if tsk else "tsukamoto"
    else:
        ftype = "mamdani"
    lines = ["[System]", f"Name='{S.name}'", f"Type='{ftype}'", "Version=2.0",
             f"NumInputs={len(S.inputs)}", f"NumOutputs={len(S.outputs)}",
             f"NumRules={len(rows)}", f"AndMethod='{_TNORM_FIS[conj] if conj else 'min'}'",
             f"OrMethod='{_SNORM_FIS[disj] if disj else 'max'}'",
             f"ImpMethod='{_TNORM_FIS[imp] if imp else 'min'}'",
             f"AggMethod='{_SNORM_FIS[agg] if agg else 'max'}'",
             f"DefuzzMethod='{_DEFUZZ_FIS[defuzz]}'" if defuzz else "DefuzzMethod=''"]
    if any(c in S.name for c in "'\n\r"):
        _refuse("the engine's name holds a quote or a line break")
    for kind, vs, vps in (("Input", S.inputs, P.inputs), ("Output", S.outputs, P.outputs)):
        for i, (v, vp) in enumerate(zip(vs, vps), start=1):
            lo, hi = np.asarray(vp.range, np.float64).tolist()
            lines += ["", f"[{kind}{i}]", f"Name='{v.name}'",
                      f"Range=[{_fis_num(lo)} {_fis_num(hi)}]", f"NumMFs={len(v.terms)}"]
            for j, (t, p) in enumerate(zip(v.terms, vp.terms), start=1):
                lines.append(f"MF{j}={_fis_term(v, t, p, len(S.inputs))}")
            if kind == "Output" and not math.isnan(float(vp.default)):
                lines.append(f"Default={_fis_num(vp.default)}")  # fuzzylite's extension
    lines += ["", "[Rules]", *rows]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- public

def load_fis(path_or_text, *, default_resolution: int | None = None,
             duplicate_terms: str = "index", semantics: str = "fuzzylite6"):
    """Loads a MATLAB Fuzzy Logic Toolbox ``.fis`` file (or its text) as an :class:`Engine`.

    Read: ``[System]`` (``AndMethod``, ``OrMethod``, ``ImpMethod``, ``AggMethod``,
    ``DefuzzMethod``), ``[InputN]``/``[OutputN]`` (``Name``, ``Range``, ``MFk``, and
    fuzzylite's ``Enabled``, ``Default``, ``LockPrevious``, ``LockRange``) and ``[Rules]``
    rows ``i1 .. in, o1 .. om (weight) : 1|2`` -- a negative code is NOT, 0 don't care,
    1 AND, 2 OR, and fuzzylite's fractional codes are hedges (``HEDGE_CODES``). Membership
    types: ``MF_TYPES`` (MATLAB's, with its parameter order, and fuzzylite's extensions).
    Names are cleaned as fuzzylite does (``valid_name``). Outputs defuzzified by
    ``wtaver``/``wtsum`` have no aggregation: MATLAB's Sugeno weighs every rule.

    Args:
        path_or_text: an ``os.PathLike`` (always a path); a ``str`` without a line break
            that names an existing file or ends in ``.fis``; any other ``str`` is the text.
        default_resolution: resolution of the integral defuzzifiers (``.fis`` has none);
            None: fuzzylite's default of ``semantics`` (``DEFAULT_RESOLUTION``: 100 for
            fuzzylite6, 1000 for fuzzylite8).
        duplicate_terms: two terms of one name in a variable. ``"index"`` (default):
            rules bind terms by position, as MATLAB does; ``"first"``/``"last"``: by name
            to the first/last such term (``"first"`` is fuzzylite C++'s FisImporter);
            ``"error"``: refuse.
        semantics: ``"fuzzylite6"`` or ``"fuzzylite8"`` (see ``ds_jax.fuzzy.SEMANTICS``).

    Raises:
        FllError: a syntax or semantic error, naming the file, the line and the token.
        FileNotFoundError, IsADirectoryError: a path that is missing or a directory.
        ValueError: a bad keyword value; TypeError: neither str nor os.PathLike.
    """
    from ._api import Engine

    structure, params = parse_fis(path_or_text, default_resolution, duplicate_terms,
                                  semantics)
    return Engine(structure, params)


def write_fis(engine, params=None, path=None) -> str:
    """``.fis`` text of ``engine`` (with ``params`` if given), full precision; also
    written to ``path`` (atomically) if given.

    ``load_fis(write_fis(e), default_resolution=<e's resolution>)`` gives ``e``'s outputs.
    What ``.fis`` cannot hold is refused with a ValueError naming it: hedges other than
    NOT and fuzzylite's coded ones, rules reading outputs (chained engines), mixed
    and/or in one rule, lock flags, disabled variables, heights other than 1, terms and
    methods without a ``.fis`` name, outputs with different defuzzifiers, aggregations or
    resolutions. The resolution itself is not stored (``.fis`` has none).
    """
    from ._api import _check_engine

    _check_engine(engine)
    text = format_fis(engine.structure, params if params is not None else engine.params)
    if path is not None:
        from .._util import atomic_text

        atomic_text(path, text)
    return text
