"""Reader and writer of IEC 61131-7 FCL (Fuzzy Control Language) with fuzzylite's extensions.

The reader turns FCL statements into the FLL reader's variables and blocks (``_fll._Var``,
``_fll._Block``) and builds the engine through ``_fll._build``, so both formats share one
set of checks and one meaning. It never evaluates text: numbers go through ``float``,
Function formulas through ``_expr``. Errors name the file (when read from one), the line
and the token.

Read: ``FUNCTION_BLOCK``; ``VAR_INPUT``/``VAR_OUTPUT`` declarations (``a, b : REAL;``,
numeric types); ``FUZZIFY``/``DEFUZZIFY`` with ``TERM`` (point lists ``(x, y) ...`` as
fuzzylite's Discrete, a number as Constant, or ``Kind parameters`` as fuzzylite writes
them), ``RANGE := (lo .. hi)``, ``METHOD``, ``ACCU``, ``DEFAULT := v [| NC]`` or ``NC``,
``LOCK : PREVIOUS | RANGE``, ``ENABLED : TRUE|FALSE``; ``RULEBLOCK`` with ``AND``/``OR``
(the other one implied by De Morgan when a rule needs it), ``ACT``, ``ACCU`` and ``RULE n :
IF ... THEN ... [WITH w];``; ``OPTION`` blocks are skipped (vendor-specific by the
standard). Keywords are case-insensitive, names are not. Comments: ``(* *)``, ``/* */``,
``//`` and ``#`` to the end of the line, lines starting with ``%`` (fuzzylite).

ds_jax extensions (fuzzylite's importer refuses them; ``write_fcl`` writes them only where
the engine needs them): ``RESOLUTION := n;`` in ``DEFUZZIFY`` (FCL has no resolution) and
``LOCK : RANGE;`` in ``FUZZIFY`` (input lock-range).
"""

from __future__ import annotations

import dataclasses
import math
import os
import re

import numpy as np

from . import _fll, _terms
from ._errors import FllError
from ._fis import DEFAULT_RESOLUTION
from ._norms import HEDGES, SNORMS, TNORMS
from ._structure import Proposition, Structure, check_semantics

FCL_SUFFIXES = (".fcl",)

# fuzzylite's FCL spellings (FclImporter/FclExporter) -> class names
_TNORM_CODES = {"MIN": "Minimum", "PROD": "AlgebraicProduct", "BDIF": "BoundedDifference",
                "DPROD": "DrasticProduct", "EPROD": "EinsteinProduct",
                "HPROD": "HamacherProduct", "NMIN": "NilpotentMinimum"}
_SNORM_CODES = {"MAX": "Maximum", "ASUM": "AlgebraicSum", "BSUM": "BoundedSum",
                "NSUM": "NormalizedSum", "DSUM": "DrasticSum", "ESUM": "EinsteinSum",
                "HSUM": "HamacherSum", "NMAX": "NilpotentMaximum"}
_DEFUZZ_CODES = {"COG": "Centroid", "COA": "Bisector", "LM": "SmallestOfMaximum",
                 "RM": "LargestOfMaximum", "MM": "MeanOfMaximum", "COGS": "WeightedAverage",
                 "COGSS": "WeightedSum"}
_DUAL = {"Minimum": "Maximum", "AlgebraicProduct": "AlgebraicSum",
         "BoundedDifference": "BoundedSum", "DrasticProduct": "DrasticSum",
         "EinsteinProduct": "EinsteinSum", "HamacherProduct": "HamacherSum",
         "NilpotentMinimum": "NilpotentMaximum"}
_DUAL_T = {snorm: tnorm for tnorm, snorm in _DUAL.items()}
_NUMERIC_TYPES = ("REAL", "LREAL", "SINT", "INT", "DINT", "LINT", "USINT", "UINT", "UDINT",
                  "ULINT")
_BLOCKS = {"VAR_INPUT": "END_VAR", "VAR_OUTPUT": "END_VAR", "VAR": "END_VAR",
           "FUZZIFY": "END_FUZZIFY", "DEFUZZIFY": "END_DEFUZZIFY",
           "RULEBLOCK": "END_RULEBLOCK", "OPTION": "END_OPTION"}
_STATEMENTS = {"TERM", "RANGE", "METHOD", "ACCU", "DEFAULT", "LOCK", "ENABLED", "RESOLUTION",
               "ACT", "RULE", "FUNCTION_BLOCK", "END_FUNCTION_BLOCK", *_BLOCKS,
               *_BLOCKS.values()}
_RULE_WORDS = {"if", "then", "is", "and", "or", "with", *HEDGES}
_NAME = re.compile(r"[A-Za-z0-9_.]+\Z")
_KIND_BY_UPPER = {k.upper(): k for k in _terms.KINDS}


# ---------------------------------------------------------------------------- text to statements


_COMMENT_OPEN = re.compile(r"\(\*|/\*|//|#")


def _strip_comments(text: str) -> str:
    """``text`` with every comment replaced by spaces (line breaks kept, so lines count).
    Linear time: each comment's end is found with one ``str.find``."""
    parts, pos = [], 0
    while (m := _COMMENT_OPEN.search(text, pos)) is not None:
        a, two = m.start(), m.group(0)
        if two in ("//", "#"):
            b = text.find("\n", a)
            b = len(text) if b < 0 else b
        else:
            close = "*)" if two == "(*" else "*/"
            b = text.find(close, a + 2)
            if b < 0:
                raise FllError(f"comment {two} is never closed by {close}",
                               text.count("\n", 0, a) + 1, two)
            b += 2
        parts += [text[pos:a], re.sub(r"[^\n]", " ", text[a:b])]
        pos = b
    parts.append(text[pos:])
    return "".join(parts)


def _head(s: str) -> str:
    """The statement keyword of ``s`` (upper case), ``AND``/``OR`` only before ``:``."""
    m = re.match(r"[A-Za-z0-9_.]+", s)  # a whole word: 'VAR1 : REAL' is no VAR
    if not m:
        return ""
    word = m.group(0).upper()
    if word in ("AND", "OR"):
        return word if s[m.end():].lstrip().startswith(":") else ""
    return word


def _statements(text: str):
    """``(line, statement)`` pairs: statements end at ``;`` or at the end of their line;
    a ``TERM`` or ``RULE`` without ``;`` continues on the next lines until one starts
    with a keyword (IEC statements may span lines; fuzzylite writes rules without ``;``).

    Also returns, for each statement that spans lines, its first line -> the ``(line,
    text)`` of its pieces (to name the line of a token in an error)."""
    out, pending, spans = [], None, {}  # pending: the pieces of an unended statement

    def flush():
        out.append((pending[0][0], " ".join(p for _, p in pending)))
        if len(pending) > 1:
            spans[pending[0][0]] = pending

    for ln, raw in enumerate(text.splitlines(), start=1):
        if raw.lstrip().startswith("%"):  # fuzzylite skips such lines
            continue
        pieces = raw.split(";")
        for k, piece in enumerate(pieces):
            s = piece.strip()
            ended = k < len(pieces) - 1
            if pending is not None:
                if k == 0 and s and (_head(s) in _STATEMENTS or _head(s) in ("AND", "OR")):
                    flush()
                    pending = None
                else:
                    if s:
                        pending.append((ln, s))
                    if ended:
                        flush()
                        pending = None
                    continue
            if not s:
                continue
            if not ended and _head(s) in ("TERM", "RULE"):
                pending = [(ln, s)]
            else:
                out.append((ln, s))
    if pending is not None:
        flush()
    return out, spans


def _token_line(e: FllError, spans: dict) -> FllError:
    """``e`` with its line moved to the continuation line that holds its token."""
    pieces = spans.get(e.line)
    if not pieces or not e.token:
        return e

    def words(text):
        return text.replace("(", " ").replace(")", " ").replace(",", " ").split()

    if e.token in words(pieces[0][1]):
        return e
    for ln, text in pieces[1:]:
        if e.token in words(text):
            return FllError(e.base, ln, e.token)
    return e


def _key_value(s: str, sep: str, ln: int, what: str) -> str:
    """The value of ``KEY sep value``; an FllError naming ``what`` otherwise."""
    _, found, value = s.partition(sep)
    if not found or not value.strip():
        raise FllError(f"expected '{s.split()[0].upper()} {sep} {what}'", ln,
                       s.split()[-1] if found or len(s.split()) > 1 else s.split()[0])
    return value.strip()


# ------------------------------------------------------------------------------------ reading


class _Reader:
    def __init__(self, semantics, default_resolution, duplicate_terms):
        self.semantics = semantics
        self.default_resolution = default_resolution
        self.duplicate_terms = duplicate_terms
        self.name = None
        self.inputs: list = []
        self.outputs: list = []
        self.declared: dict = {}  # name -> (_Var, line)
        self.described: set = set()  # names with a FUZZIFY/DEFUZZIFY block
        self.blocks: list = []
        self.accu_set: dict = {}  # output name -> (S-norm, line, where)
        self.block_accu: dict = {}  # block index -> (S-norm, line)
        self.rule_words: list = []  # per block: [(rule text, line)] as written
        self.n_rules = 0
        self.spans: dict = {}  # first line -> pieces of statements spanning lines

    # ---- blocks
    def read(self, text):
        stmts, self.spans = _statements(_strip_comments(text))
        if not stmts or _head(stmts[0][1]) != "FUNCTION_BLOCK":
            # never quote the content of a file that may not be FCL at all
            raise FllError("not an FCL engine: the first statement should be "
                           "'FUNCTION_BLOCK name'", stmts[0][0] if stmts else None)
        last = stmts[-1][0]
        block, obj, ended = None, None, None
        stmts.reverse()  # a stack: statements left to read, the next one last
        while stmts:
            ln, s = stmts.pop()
            head = _head(s)
            if ended is not None:
                raise FllError(f"text after END_FUNCTION_BLOCK (line {ended}): ds_jax reads "
                               "one FUNCTION_BLOCK per file", ln, s.split()[0])
            if block is not None:
                if head == _BLOCKS[block]:
                    block, obj = None, None
                    continue
                if head in _BLOCKS or head in ("FUNCTION_BLOCK", "END_FUNCTION_BLOCK"):
                    raise FllError(f"expected {_BLOCKS[block]} before {head}", ln, head)
                if block == "OPTION":
                    continue
                if block in ("VAR_INPUT", "VAR_OUTPUT"):
                    self.declare(s, ln, block == "VAR_OUTPUT")
                elif block in ("FUZZIFY", "DEFUZZIFY"):
                    self.var_statement(obj, s, head, ln)
                else:
                    self.block_statement(obj, s, head, ln)
                continue
            if head == "FUNCTION_BLOCK":
                if self.name is not None:
                    raise FllError("a second FUNCTION_BLOCK: ds_jax reads one per file", ln,
                                   head)
                self.name = s[len(head):].strip()
            elif head == "END_FUNCTION_BLOCK":
                ended = ln
            elif head == "VAR":
                raise FllError("local variables (VAR ... END_VAR) are not supported; declare "
                               "VAR_INPUT or VAR_OUTPUT", ln, s.split()[0])
            elif head in ("VAR_INPUT", "VAR_OUTPUT", "OPTION"):
                rest = s[len(head):].strip()
                if rest:  # 'VAR_INPUT x : REAL;' on one line
                    stmts.append((ln, rest))
                block = head
            elif head in ("FUZZIFY", "DEFUZZIFY"):
                block, obj = head, self.open_variable(s, head, ln)
            elif head == "RULEBLOCK":
                parts = s.split()
                if len(parts) > 2:
                    raise FllError("RULEBLOCK takes one name", ln, parts[2])
                if len(parts) == 2 and not _NAME.match(parts[1]):
                    raise FllError("a rule block name is letters, digits, '_' and '.'", ln,
                                   parts[1])
                obj = _fll._Block(parts[1] if len(parts) == 2 else "", ln)
                self.blocks.append(obj)
                self.rule_words.append([])
                block = head
            elif head in _BLOCKS.values():
                raise FllError(f"{head} without its opening block", ln, head)
            else:
                raise FllError("expected VAR_INPUT, VAR_OUTPUT, FUZZIFY, DEFUZZIFY, RULEBLOCK, "
                               "OPTION or END_FUNCTION_BLOCK", ln, s.split()[0])
        if block is not None:
            raise FllError(f"{block} block is never closed by {_BLOCKS[block]}", last,
                           "<end>")
        if ended is None:
            raise FllError("END_FUNCTION_BLOCK is missing", last, "<end>")

    def declare(self, s, ln, output):
        names, colon, rest = s.partition(":")
        typ = rest.split()
        if not colon or not names.strip():
            raise FllError("expected 'name : REAL' in a variable declaration", ln,
                           s.split()[0])
        if ":=" in s:
            raise FllError("initial values of declared variables are not supported", ln, ":=")
        if len(typ) != 1 or typ[0].upper() not in _NUMERIC_TYPES:
            raise FllError(f"expected a numeric type, one of {list(_NUMERIC_TYPES)}", ln,
                           typ[0] if typ else "<end>")
        for name in names.split(","):
            name = name.strip()
            _name_or_error(name, "variable", ln)
            if name in self.declared:
                raise FllError(f"variable declared twice (first on line "
                               f"{self.declared[name][1]})", ln, name)
            if len(self.declared) >= _fll.MAX_VARIABLES:
                raise FllError(f"more than {_fll.MAX_VARIABLES} variables are not supported",
                               ln, name)
            v = _fll._Var(name, ln, output)
            self.declared[name] = (v, ln)
            (self.outputs if output else self.inputs).append(v)

    def open_variable(self, s, head, ln):
        parts = s.split()
        if len(parts) != 2:
            raise FllError(f"{head} needs one variable name", ln,
                           parts[2] if len(parts) > 2 else head)
        name = parts[1]
        output = head == "DEFUZZIFY"
        if name not in self.declared:
            where = "VAR_OUTPUT" if output else "VAR_INPUT"
            raise FllError(f"{head} of a variable not declared in {where}", ln, name)
        v = self.declared[name][0]
        if v.output != output:
            raise FllError(f"{name!r} is declared as an {'output' if v.output else 'input'}; "
                           f"use {'DEFUZZIFY' if v.output else 'FUZZIFY'}", ln, name)
        if name in self.described:
            raise FllError(f"a second {head} block for the same variable", ln, name)
        self.described.add(name)
        v.block_line = ln
        return v

    # ---- statements of FUZZIFY / DEFUZZIFY
    def var_statement(self, v, s, head, ln):
        dz = v.output
        if head == "TERM":
            self.term(v, s, ln)
        elif head == "RANGE":
            value = _key_value(s, ":=", ln, "(minimum .. maximum)")
            inner = value.strip()
            if inner.startswith("(") and inner.endswith(")"):
                inner = inner[1:-1]
            lo, dots, hi = inner.partition("..")
            if not dots or not lo.strip() or not hi.strip():
                raise FllError("expected RANGE := (minimum .. maximum)", ln, inner)
            lo_v, hi_v = _fll._number(lo.strip(), ln), _fll._number(hi.strip(), ln)
            _fll._var_key(v, "range", f"{_fll._fmt(lo_v)} {_fll._fmt(hi_v)}", ln, 6)
        elif head == "ENABLED":
            v.enabled = _boolean(s, ln)
        elif head == "LOCK":
            flags = [f.strip().upper() for f in _key_value(s, ":", ln, "PREVIOUS | RANGE")
                     .split("|")]
            allowed = ("PREVIOUS", "RANGE") if dz else ("RANGE",)
            for f in flags:
                if f not in allowed:
                    raise FllError(f"expected lock flags {' | '.join(allowed)}", ln, f)
            v.lock_range = v.lock_range or "RANGE" in flags
            if "PREVIOUS" in flags:
                v.lock_previous = True
        elif dz and head == "METHOD":
            value = _key_value(s, ":", ln, "COG")
            name = _DEFUZZ_CODES.get(value.upper(), value)
            if value.upper() == "NONE":
                v.defuzzifier = None
            elif name not in _fll._DEFUZZ:
                raise FllError(f"unknown defuzzification method; expected one of "
                               f"{[*_DEFUZZ_CODES, 'NONE']} or a fuzzylite class name "
                               f"{list(_fll._DEFUZZ)}", ln, value)
            else:
                v.defuzzifier = name
        elif dz and head == "RESOLUTION":
            tok = _key_value(s, ":=", ln, "an integer")
            r = _fll._number(tok, ln)
            if not (math.isfinite(r) and r == int(r) and 1 <= r <= _fll.MAX_RESOLUTION):
                raise FllError(f"RESOLUTION must be an integer in [1, {_fll.MAX_RESOLUTION}]",
                               ln, tok)
            v.resolution = int(r)
        elif dz and head == "ACCU":
            if v.name in self.accu_set:
                raise FllError(f"ACCU given twice for {v.name!r}", ln, head)
            v.aggregation = _norm(_key_value(s, ":", ln, "MAX"), _SNORM_CODES, SNORMS, ln,
                                  "accumulation (S-norm)")
            self.accu_set[v.name] = (v.aggregation, ln, "its DEFUZZIFY block")
        elif dz and head == "DEFAULT":
            value = _key_value(s, ":=", ln, "a number or NC")
            number, bar, nc = value.partition("|")
            if not bar and number.strip().upper() == "NC":
                v.default, v.lock_previous = math.nan, True
                return
            if bar and nc.strip().upper() != "NC":
                raise FllError("expected NC after '|'", ln, nc.strip() or "|")
            v.default = _fll._number(number.strip(), ln)
            v.lock_previous = v.lock_previous or bool(bar)
        else:
            allowed = ("TERM, RANGE, METHOD, ACCU, DEFAULT, LOCK, ENABLED, RESOLUTION" if dz
                       else "TERM, RANGE, LOCK, ENABLED")
            raise FllError(f"unexpected statement in {'DEFUZZIFY' if dz else 'FUZZIFY'} "
                           f"{v.name}; expected {allowed} or "
                           f"{'END_DEFUZZIFY' if dz else 'END_FUZZIFY'}", ln,
                           s.split()[0])

    def term(self, v, s, ln):
        m = re.match(r"\S+\s+([^\s:]+)\s*:=\s*(.*)\Z", s, re.DOTALL)
        if not m:
            raise FllError("expected 'TERM name := definition'", ln,
                           s.split()[1] if len(s.split()) > 1 else "TERM")
        name, body = m.group(1), m.group(2).strip()
        _name_or_error(name, "term", ln)
        if not body:
            raise FllError(f"term {name!r} has no definition", ln, name)
        if body.startswith("("):
            nums = _points(body, name, ln)
            value = f"{name} Discrete " + " ".join(nums)
        else:
            first, rest = (body.split(None, 1) + [""])[:2]
            if _fll._looks_numeric(first) and not rest.strip():
                value = f"{name} Constant {first}"
            else:
                kind = _KIND_BY_UPPER.get(first.upper(), first)
                value = f"{name} {kind} {rest.strip()}"
        _fll._var_key(v, "term", value, ln, 6, self.duplicate_terms)

    # ---- statements of RULEBLOCK
    def block_statement(self, b, s, head, ln):
        if head == "AND":
            b.conjunction = _norm(_key_value(s, ":", ln, "MIN"), _TNORM_CODES, TNORMS, ln,
                                  "AND (T-norm)")
        elif head == "OR":
            b.disjunction = _norm(_key_value(s, ":", ln, "MAX"), _SNORM_CODES, SNORMS, ln,
                                  "OR (S-norm)")
        elif head == "ACT":
            b.implication = _norm(_key_value(s, ":", ln, "MIN"), _TNORM_CODES, TNORMS, ln,
                                  "ACT (T-norm)")
        elif head == "ACCU":
            k = len(self.blocks) - 1
            if k in self.block_accu:
                raise FllError("ACCU given twice in one RULEBLOCK", ln, head)
            self.block_accu[k] = (_norm(_key_value(s, ":", ln, "MAX"), _SNORM_CODES, SNORMS,
                                        ln, "accumulation (S-norm)"), ln)
        elif head == "ENABLED":
            b.enabled = _boolean(s, ln)
        elif head == "RULE":
            label, colon, text = s[4:].partition(":")
            if not colon or len(label.split()) > 1:
                raise FllError("expected 'RULE n : IF ... THEN ...'", ln,
                               label.split()[1] if len(label.split()) > 1 else "RULE")
            self.n_rules += 1
            if self.n_rules > _fll.MAX_RULES:
                raise FllError(f"more than {_fll.MAX_RULES} rules are not supported", ln,
                               "RULE")
            if len(text) > _fll.MAX_RULE_LENGTH:
                raise FllError(f"rule longer than {_fll.MAX_RULE_LENGTH:,} characters", ln,
                               "RULE")
            self.rule_words[-1].append((text, ln))
        else:
            raise FllError("unexpected statement in RULEBLOCK; expected AND, OR, ACT, ACCU, "
                           "ENABLED, RULE or END_RULEBLOCK", ln, s.split()[0])

    # ---- the engine
    def build(self):
        for v in self.outputs:  # the FLL builder's message would say 'range:'
            if v.defuzzifier in _fll.INTEGRAL_DEFUZZIFIERS and v.range_line is None:
                raise FllError(f"output {v.name!r} is defuzzified by {v.defuzzifier}, which "
                               "integrates over its range: give RANGE := (lo .. hi) in its "
                               "DEFUZZIFY block", v.block_line, v.name)
        names = set(self.declared)
        for v in self.inputs + self.outputs:
            names.update(t.name for t, _ in v.terms)
        for b, rules in zip(self.blocks, self.rule_words):
            uses = set()
            for text, ln in rules:
                words = _rule_tokens(text, names, self.declared, ln)
                if "then" in words:
                    uses.update(w for w in words[:words.index("then")] if w in ("and", "or"))
                b.rules.append((" ".join(words), ln))
            # IEC 61131-7: AND and OR are used pair-wise (De Morgan); one implies the other
            if "or" in uses and b.disjunction is None and b.conjunction in _DUAL:
                b.disjunction = _DUAL[b.conjunction]
            if "and" in uses and b.conjunction is None and b.disjunction in _DUAL_T:
                b.conjunction = _DUAL_T[b.disjunction]
        structure, params = _fll._build(self.name or "", "", self.inputs, self.outputs,
                                        self.blocks, 6, self.default_resolution,
                                        self.duplicate_terms, self.semantics)
        return self.block_accumulations(structure), params

    def block_accumulations(self, S: Structure) -> Structure:
        """IEC's ACCU of a RULEBLOCK: the aggregation of every output its rules conclude."""
        if not self.block_accu:
            return S
        outs = list(S.outputs)
        for k, (snorm, ln) in sorted(self.block_accu.items()):
            for j in sorted({c.var for r in S.blocks[k].rules for c in r.consequents}):
                v = outs[j]
                prev = self.accu_set.get(v.name)
                if prev is not None and prev[0] != snorm:
                    raise FllError(f"ACCU {snorm} for output {v.name!r} contradicts ACCU "
                                   f"{prev[0]} of {prev[2]} (line {prev[1]})", ln, "ACCU")
                self.accu_set[v.name] = (snorm, ln, "the RULEBLOCK")
                outs[j] = dataclasses.replace(v, aggregation=snorm)
        return dataclasses.replace(S, outputs=tuple(outs))


def _bad_name(name: str) -> bool:
    return (not _NAME.match(name) or name.upper() in _STATEMENTS
            or name.lower() in _RULE_WORDS)


def _name_or_error(name: str, what: str, ln: int):
    if _bad_name(name):
        raise FllError(f"expected a {what} name: letters, digits, '_' and '.', and not a "
                       "keyword", ln, name or "<empty>")


def _boolean(s, ln):
    value = _key_value(s, ":", ln, "TRUE or FALSE").upper()
    if value not in ("TRUE", "FALSE"):
        raise FllError("expected TRUE or FALSE", ln, value)
    return value == "TRUE"


def _norm(value, codes, table, ln, what):
    """Class name (or None for NONE) of a norm written as a code (MIN) or class name."""
    if value.upper() == "NONE":
        return None
    name = codes.get(value.upper(), value)
    if name not in table:
        raise FllError(f"unknown {what}; expected one of {[*codes, 'NONE']} or a fuzzylite "
                       f"class name {sorted(table)}", ln, value)
    return name


def _points(body: str, name: str, ln: int) -> list[str]:
    """``(x, y) (x, y) ... [height]`` as the number tokens ``x y x y ... [height]``."""
    toks = body.replace("(", " ( ").replace(")", " ) ").replace(",", " , ").split()
    out, i = [], 0
    while i < len(toks) and toks[i] == "(":
        pair = toks[i:i + 5]
        shape = [t if t in ("(", ")", ",") else "n" for t in pair] + ["<end>"] * (5 - len(pair))
        for k, want in enumerate(("(", "n", ",", "n", ")")):
            if shape[k] != want:
                raise FllError(f"term {name!r}: expected points '(x, y)'", ln,
                               pair[k] if k < len(pair) else "<end>")
        for t in (pair[1], pair[3]):
            if not _fll._looks_numeric(t):
                raise FllError(f"term {name!r}: point coordinates must be numbers (variables "
                               "in points are not supported)", ln, t)
        out += [pair[1], pair[3]]
        i += 5
    rest = toks[i:]
    if len(rest) > 1 or (rest and not _fll._looks_numeric(rest[0])):
        raise FllError(f"term {name!r}: after the points only a height may follow", ln,
                       rest[-1] if len(rest) > 1 else rest[0])
    return out + rest


def _rule_tokens(text: str, names: set, variables: dict, ln: int) -> list[str]:
    """The words of an FCL rule in fuzzylite's spelling: keywords and hedges lower case
    (unless the word is a name), ``,`` between conclusions as ``and``, ``NOT x IS a`` as
    ``x is not a``; ``NOT (...)`` is refused (only propositions can be negated)."""
    toks = text.replace("(", " ( ").replace(")", " ) ").replace(",", " , ").split()
    words = [t.lower() if t not in names and t.lower() in _RULE_WORDS else t for t in toks]
    out, i, then = [], 0, False
    while i < len(words):
        w = words[i]
        if w == "then":
            then = True
        if w == "," and then:
            w = "and"
        if (w == "not" and not then and i + 2 < len(words) and words[i + 1] in variables
                and words[i + 2] == "is"):
            out += [words[i + 1], "is", "not"]
            i += 3
            continue
        if w == "not" and i + 1 < len(words) and words[i + 1] == "(":
            raise FllError("NOT before a parenthesised condition is not supported; negate "
                           "single propositions (x IS NOT a)", ln, toks[i])
        out.append(w)
        i += 1
    return out


def parse_fcl(path_or_text, default_resolution: int | None = None,
              duplicate_terms: str = "error", semantics: str = "fuzzylite6"):
    """Parses FCL into ``(Structure, EngineParams)``. See ``load_fcl``."""
    check_semantics(semantics)
    if default_resolution is None:
        default_resolution = DEFAULT_RESOLUTION[semantics]
    if (isinstance(default_resolution, bool) or not isinstance(default_resolution, int)
            or not 1 <= default_resolution <= _fll.MAX_RESOLUTION):
        raise ValueError(f"default_resolution must be None or an int in [1, "
                         f"{_fll.MAX_RESOLUTION}], got {default_resolution!r}")
    if duplicate_terms not in _fll.DUPLICATE_TERMS:
        raise ValueError(f"duplicate_terms must be one of {_fll.DUPLICATE_TERMS}, got "
                         f"{duplicate_terms!r}")
    if _fll._is_path(path_or_text, FCL_SUFFIXES):
        where = os.fspath(path_or_text)
        text = _fll.read_text(where, _fll.MAX_TEXT, "FCL file")
    else:
        where = None
        if len(path_or_text) > _fll.MAX_TEXT:
            raise FllError(f"FCL text is longer than {_fll.MAX_TEXT} characters")
        text = path_or_text
    text = text.removeprefix("\ufeff")  # a UTF-8 byte order mark
    reader = _Reader(semantics, default_resolution, duplicate_terms)
    try:
        reader.read(text)
        return reader.build()
    except FllError as e:
        e = _token_line(e, reader.spans)
        raise FllError(e.base if where is None else f"{where}: {e.base}", e.line,
                       e.token) from None


# ------------------------------------------------------------------------------------ writing


def _check_name(name: str, what: str, problems: list):
    if _bad_name(name):
        problems.append(f"{what} {name!r} (FCL names are letters, digits, '_' and '.', and "
                        "not a keyword)")


def _hedges(node):
    if isinstance(node, Proposition):
        return set(node.hedges)
    return _hedges(node.left) | _hedges(node.right)


def _code(name, codes):
    inverse = {v: k for k, v in codes.items()}
    return inverse.get(name, name)


def _comment(description: str, indent: str = "  ") -> list[str]:
    """A description as a ``//`` comment line (FCL has no place for it; not read back)."""
    one_line = " ".join(description.splitlines())
    return [f"{indent}// {one_line}"] if one_line.strip() else []


def format_fcl(structure: Structure, params, fuzzylite_compatible: bool = False) -> str:
    """FCL text of an engine at full precision; ValueError naming all FCL cannot hold."""
    S, P = structure, params
    problems, extensions = [], []
    if re.search(r"[;#\n\r]|//|\(\*|/\*", S.name):
        problems.append(f"engine name {S.name!r} (it holds a comment or ';')")
    if S.dialect != 6 and (any(v.lock_previous for v in S.outputs)
                           or any(v.lock_range for v in S.inputs)):
        problems.append("fuzzylite 5 locking semantics (the engine was read as FLL 5.x); FCL "
                        "is read with fuzzylite 6 semantics")
    for name, _ in getattr(S, "hedges", ()):
        problems.append(f"formula hedge {name!r} (FCL has no spelling for HedgeFunction)")
    default_res = DEFAULT_RESOLUTION[S.semantics]
    lines = ["//Code automatically generated with ds_jax.", "",
             f"FUNCTION_BLOCK {S.name}".rstrip(), *_comment(S.description, ""), "",
             "VAR_INPUT"]
    lines += [f"  {v.name}: REAL;" for v in S.inputs]
    lines += ["END_VAR", "", "VAR_OUTPUT"]
    lines += [f"  {v.name}: REAL;" for v in S.outputs]
    lines += ["END_VAR", ""]

    def terms(var, vp):
        _check_name(var.name, "variable", problems)
        for t, p in zip(var.terms, vp.terms):
            _check_name(t.name, f"term of {var.name!r}", problems)
            arr = np.asarray(p, np.float64).tolist()
            if t.kind == "Function":
                body = f"Function {t.expr.text}"
            elif t.kind == "Constant":
                body = _fll._fmt(arr[0])
            elif t.kind == "Discrete":
                xy, h = arr[:-1], arr[-1]
                body = " ".join(f"({_fll._fmt(a)}, {_fll._fmt(b)})"
                                for a, b in zip(xy[0::2], xy[1::2]))
                if h != 1.0:
                    body += f" {_fll._fmt(h)}"
            else:
                if _terms.KINDS[t.kind].has_height and arr and arr[-1] == 1.0:
                    arr = arr[:-1]
                body = " ".join([t.kind, *map(_fll._fmt, arr)])
            lines.append(f"  TERM {t.name} := {body};")

    def opening(keyword, v, vp):
        lines.extend([f"{keyword} {v.name}", *_comment(v.description)])
        if not v.enabled:
            lines.append("  ENABLED : FALSE;")
        lines.append(f"  RANGE := ({_fll._fmt(vp.range[0])} .. {_fll._fmt(vp.range[1])});")

    for v, vp in zip(S.inputs, P.inputs):
        opening("FUZZIFY", v, vp)
        if v.lock_range:
            lines.append("  LOCK : RANGE;")
            extensions.append(f"LOCK : RANGE of input {v.name!r}")
        terms(v, vp)
        lines += ["END_FUZZIFY", ""]
    for v, vp in zip(S.outputs, P.outputs):
        opening("DEFUZZIFY", v, vp)
        terms(v, vp)
        d = v.defuzzifier
        if d is not None:
            lines.append(f"  METHOD : {_code(d, _DEFUZZ_CODES)};")
            if d not in _DEFUZZ_CODES.values():
                extensions.append(f"defuzzifier {d} of {v.name!r} (a ds_jax extension)")
            if d in _fll.INTEGRAL_DEFUZZIFIERS and v.resolution != default_res:
                lines.append(f"  RESOLUTION := {v.resolution};")
                extensions.append(f"RESOLUTION {v.resolution} of {v.name!r} (FCL's "
                                  f"{_code(d, _DEFUZZ_CODES)} means {default_res} under "
                                  f"{S.semantics})")
            if d in ("WeightedAverage", "WeightedSum") and v.weighted_type != "Automatic":
                tsk = {t.kind in ("Constant", "Linear", "Function") for t in v.terms}
                inferred = ("TakagiSugeno" if tsk == {True} else
                            "Tsukamoto" if tsk == {False} else None)
                if v.terms and inferred != v.weighted_type:
                    problems.append(f"{d} {v.weighted_type} of output {v.name!r}: FCL's "
                                    f"{_code(d, _DEFUZZ_CODES)} infers the type from the "
                                    "terms, which would give another type here")
        if v.aggregation is not None:
            if v.aggregation not in SNORMS:
                problems.append(f"aggregation {v.aggregation!r} of output {v.name!r}")
            lines.append(f"  ACCU : {_code(v.aggregation, _SNORM_CODES)};")
        lines.append(f"  DEFAULT := {_fll._fmt(vp.default)}{' | NC' if v.lock_previous else ''};")
        if v.lock_range:
            lines.append(f"  LOCK : {'PREVIOUS | ' if v.lock_previous else ''}RANGE;")
        lines += ["END_DEFUZZIFY", ""]
    for blk, w in zip(S.blocks, P.weights):
        lines.append(f"RULEBLOCK {blk.name}".rstrip())
        lines += _comment(blk.description)
        if blk.name and not _NAME.match(blk.name):
            problems.append(f"rule block name {blk.name!r}")
        if not blk.enabled:
            lines.append("  ENABLED : FALSE;")
        for key, op, codes, table in (("AND", blk.conjunction, _TNORM_CODES, TNORMS),
                                      ("OR", blk.disjunction, _SNORM_CODES, SNORMS),
                                      ("ACT", blk.implication, _TNORM_CODES, TNORMS)):
            if op is not None:
                if op not in table:
                    problems.append(f"{key} operator {op!r} of rule block {blk.name!r}")
                lines.append(f"  {key} : {_code(op, codes)};")
        if blk.activation != "General":
            problems.append(f"activation {blk.activation!r} of rule block {blk.name!r} (FCL "
                            "has only fuzzylite's General activation)")
        weights = np.asarray(w, np.float64).tolist()
        for k, (rule, wt) in enumerate(zip(blk.rules, weights), start=1):
            used = _hedges(rule.antecedent).union(*(c.hedges for c in rule.consequents))
            for h in sorted(used - set(HEDGES)):
                problems.append(f"hedge {h!r} in rule {k} of rule block {blk.name!r}")
            lines.append(f"  RULE {k} : {_fll._rule_text(rule, S, wt)};")
        lines += ["END_RULEBLOCK", ""]
    lines.append("END_FUNCTION_BLOCK")
    if fuzzylite_compatible:
        problems += [f"{e}, which fuzzylite's FCL importer cannot read" for e in extensions]
    if problems:
        raise ValueError("FCL cannot hold this engine's " + "; ".join(dict.fromkeys(problems)))
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------ public


def load_fcl(path_or_text, *, default_resolution: int | None = None,
             duplicate_terms: str = "error", semantics: str = "fuzzylite6"):
    """Loads an engine from an IEC 61131-7 FCL file or text (fuzzylite's dialect included).

    Args:
        path_or_text: an ``os.PathLike`` (always a path); a ``str`` without a line break
            that names an existing file or ends in ``.fcl`` (a path); any other ``str`` is
            FCL text.
        default_resolution: resolution of integral defuzzifiers (COG, COA, LM, RM, MM)
            without a ``RESOLUTION`` line (FCL has none; ds_jax's extension). None: what
            fuzzylite's own FCL importer uses, 100 under ``"fuzzylite6"`` (fuzzylite 6.0),
            1000 under ``"fuzzylite8"`` (fuzzylite C++ main).
        duplicate_terms: as for :func:`load_fll` (``"error"``, ``"first"``, ``"last"``).
        semantics: ``"fuzzylite6"`` or ``"fuzzylite8"``, as for :func:`load_fll`.

    Returns:
        An :class:`Engine`.

    Raises:
        FllError: syntax or semantic error, naming the file (when read from one), the line
            and the token; a file that is not FCL (its content is not quoted).
        FileNotFoundError, IsADirectoryError: the path is missing or a directory.
        TypeError: ``path_or_text`` is neither a str nor an os.PathLike.
        ValueError: a bad keyword argument.
    """
    from ._api import Engine

    structure, params = parse_fcl(path_or_text, default_resolution, duplicate_terms,
                                  semantics)
    return Engine(structure, params)


def write_fcl(engine, params=None, *, path=None, fuzzylite_compatible: bool = False) -> str:
    """FCL text of ``engine`` (with ``params`` if given) at full precision, in fuzzylite's
    dialect; also written to ``path`` if given.

    ``load_fcl(write_fcl(e), semantics=e.structure.semantics)`` gives the outputs of
    ``e``. Descriptions become ``//`` comments (FCL has no place for them; not read back).

    Args:
        engine: an :class:`Engine`.
        params: parameters to write instead of ``engine.params``.
        path: a file to write (atomically) as well.
        fuzzylite_compatible: refuse the ds_jax extensions (``RESOLUTION``, input ``LOCK :
            RANGE``, ds_jax-only defuzzifiers) instead of writing them, so that fuzzylite's
            FCL importer reads the file with the same meaning.

    Raises:
        ValueError: what FCL cannot hold, every item named: activation methods other than
            General, formula-defined norms and hedges, names that are not FCL
            identifiers, an explicit weighted type that FCL's inference would change,
            fuzzylite 5 locking semantics; with ``fuzzylite_compatible``, the extensions.
        TypeError: ``engine`` is not an Engine.
    """
    from ._api import _check_engine
    from ._structure import numpy_params

    _check_engine(engine)
    text = format_fcl(engine.structure, numpy_params(params if params is not None
                                                     else engine.params),
                      fuzzylite_compatible)
    if path is not None:
        from .._util import atomic_text

        atomic_text(path, text)
    return text
