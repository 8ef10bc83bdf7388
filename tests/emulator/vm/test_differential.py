"""Differential regression of the program VM against an independent model of the firmware (``tools/vmcheck``).

``differential/gen*.nbc`` are random programs the generator wrote (seeded); each ``.rxe`` is what nbc made of it,
``.sym`` nbc's symbol table, ``.json`` the results the model predicts; ``*_v5`` ones are compiled for file version 5
(firmware 1.0x, ``nbc -v=105``: no floats).  Every program runs on a ``VirtualBrick``
(uploaded and started as a PC would) and each result variable is one test.  ``float_single.nbc`` is the hand-made
smallest form of the float mismatches the generator found (the VM did float maths in double precision; fixed in
23df192).  A result the VM gets wrong because of a confirmed VM bug goes into ``KNOWN_BUGS`` and is
``xfail(strict=True)``: the suite stays green, the bug stays visible, and the entry must go when it is fixed.

The generator must still write the committed sources and expectations from the same seeds (no compiler needed;
test_compiled_fresh.py checks that nbc still makes the committed ``.rxe`` of each).  With ``nbc`` installed our
disassembler's listing of each program must equal ``nbc -x``'s.
"""

from __future__ import annotations

import json
import shutil
from functools import cache
from pathlib import Path

import pytest

from tools import vmcheck

HERE = Path(__file__).parent / "differential"
GENERATED = sorted(p.stem for p in HERE.glob("gen*.json"))
NBC = shutil.which("nbc")
needs_nbc = pytest.mark.skipif(NBC is None, reason="nbc (NXC/NBC compiler, Debian package 'nbc') is not installed: "
                                                     "no nbc -x listing to compare the disassembler with")

#: (program, result) → "VM bug: …, <file/function at fault>" for each generated result a confirmed VM bug gets
#: wrong (none open: the float single-precision bug of float_single.nbc was fixed in 23df192)
KNOWN_BUGS: dict[tuple[str, str], str] = {}

#: float_single.nbc: result → expected (see the comments in the source)
FLOAT_SINGLE_EXPECTED = {"r_sub": 16777216, "r_add": 16777216, "r_and": 0, "r_mod": 0, "r_cmp": 1, "r_ctl": 1.75}


def meta(name: str) -> dict:
    return json.loads((HERE / f"{name}.json").read_text())


@cache
def run(name: str, names: tuple[str, ...]) -> tuple[str, dict]:
    sym = vmcheck.symbols((HERE / f"{name}.sym").read_text())
    return vmcheck.run_rxe((HERE / f"{name}.rxe").read_bytes(), list(names), sym)


def run_generated(name: str) -> tuple[str, dict]:
    return run(name, tuple(meta(name)["expected"]))


def cases() -> list:
    out = []
    for name in GENERATED:
        for result in meta(name)["expected"]:
            reason = KNOWN_BUGS.get((name, result))
            marks = [pytest.mark.xfail(strict=True, reason=reason)] if reason else []
            out.append(pytest.param(name, result, marks=marks, id=f"{name}-{result}"))
    return out


def test_the_corpus_is_there():
    assert len(GENERATED) >= 4
    assert sum(len(meta(n)["expected"]) for n in GENERATED) >= 150


@pytest.mark.parametrize("name", GENERATED)
def test_generated_program_ends_normally(name):
    state, _ = run_generated(name)
    assert state == "done"


@pytest.mark.parametrize("name,result", cases())
def test_generated_result(name, result):
    m = meta(name)
    _state, got = run_generated(name)
    exp = m["expected"][result]
    assert vmcheck.same(exp, got[result]), f"{m['kinds'][result]}: expected {exp!r}, got {got[result]!r}"


@pytest.mark.parametrize("result", list(FLOAT_SINGLE_EXPECTED))
def test_float_is_single_precision(result):
    state, got = run("float_single", tuple(FLOAT_SINGLE_EXPECTED))
    assert state == "done"
    assert vmcheck.same(FLOAT_SINGLE_EXPECTED[result], got[result]), got[result]


def test_the_model_catches_a_wrong_value():
    """The comparison can fail: a result off by one, of the wrong type or length is a mismatch."""
    assert not vmcheck.same(3, 4) and not vmcheck.same(3, 3.0) and not vmcheck.same([1, 2], [1])
    assert not vmcheck.same(1.5, 1) and vmcheck.same([0.5, [1]], [0.5, [1]])


@pytest.mark.parametrize("name", GENERATED)
def test_generator_still_writes_the_committed_program(name):
    """The seed still gives the committed source and the model still predicts the committed results (that nbc
    still compiles each source to the committed ``.rxe`` is test_compiled_fresh.py's check)."""
    m = meta(name)
    prog = vmcheck.generate(m["seed"], m["cases"], m.get("v5", False))
    assert prog.source() == (HERE / f"{name}.nbc").read_text()
    assert json.loads(json.dumps(prog.expected)) == m["expected"]


@needs_nbc
@pytest.mark.parametrize("name", [*GENERATED, "float_single"])
def test_disassembler_matches_nbc(name):
    assert vmcheck.disasm_diff(HERE / f"{name}.rxe") == []
