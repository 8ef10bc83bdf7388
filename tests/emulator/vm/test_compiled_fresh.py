"""The committed ``.rxe`` files are what ``nbc`` makes of their sources today (the stale-executable check).

Every NXC/NBC source under ``tests/emulator/vm/`` and ``hil/labs/nxc/`` has its executable committed beside it, and
``tools/rxe-manifest.json`` (written by ``tools/rebuild_rxe.py``, which compiles them) records per source the digest
of what nbc reads — the source, the project's own ``#include`` files, the options a first line asks for
(``// nbc-options: -v=105``), nbc's version — and of the ``.rxe`` nbc made.  So:

- without nbc (the README's test command), a source, include or ``.rxe`` changed since it was compiled is caught by
  its digest: someone changed a source without recompiling;
- with nbc (CI installs the Debian package 1.2.1.r4), every source the manifest does not vouch for is recompiled and
  compared byte for byte (all of them when the installed nbc is another version), and one program is compiled on
  every run to check that nbc still makes the committed bytes and makes them deterministically — the manifest's
  claim itself is tested, without the ~50 s of recompiling all of them (each run parses the whole NXC header).
"""

from __future__ import annotations

import pytest

from tools import rebuild_rxe as rx

NBC = rx.nbc_path()

needs_nbc = pytest.mark.skipif(NBC is None, reason="nbc (NXC/NBC compiler, Debian package 'nbc') is not "
                                                     "installed: the committed .rxe files cannot be rebuilt")
FIX = "recompile with `python tools/rebuild_rxe.py` (nbc installed) and commit the .rxe and tools/rxe-manifest.json"


@pytest.fixture(scope="module")
def nbc_version() -> str:
    return rx.nbc_version(NBC)


def test_every_source_has_its_committed_rxe():
    missing = [rx.key(s) for s in rx.sources() if not s.with_suffix(".rxe").exists()]
    assert len(rx.sources()) >= 30, "the program sources were not found"
    assert not missing, f"sources without a committed .rxe next to them: {missing}"


def test_manifest_vouches_for_every_committed_rxe():
    version, manifest = rx.load_manifest()
    assert version.startswith("Next Byte Codes Compiler"), "tools/rxe-manifest.json names no nbc version"
    unrecorded = [rx.key(s) for s in rx.sources() if not rx.is_recorded(s, version, manifest)]
    assert not unrecorded, f"changed since nbc compiled them (source, include, options or .rxe): {unrecorded}; {FIX}"
    gone = sorted(set(manifest) - {rx.key(s) for s in rx.sources()})
    assert not gone, f"manifest entries without a source: {gone}; {FIX}"


def test_a_changed_source_is_not_vouched_for(tmp_path, monkeypatch):
    """The digest covers the source and its includes: editing either loses the manifest's word."""
    (tmp_path / "lib.h").write_text("#define K 1\n")
    src = tmp_path / "p.nxc"
    src.write_text('// nbc-options: -v=105\n#include "lib.h"\ntask main() { NumOut(0, 0, K); }\n')
    (tmp_path / "p.rxe").write_bytes(b"MindstormsNXT\0")
    monkeypatch.setattr(rx, "ROOT", tmp_path)
    manifest = {"p.nxc": {"source": rx.source_digest(src, "v1"), "rxe": rx.file_digest(tmp_path / "p.rxe")}}
    assert rx.is_recorded(src, "v1", manifest)
    assert not rx.is_recorded(src, "v2", manifest)  # another nbc
    (tmp_path / "lib.h").write_text("#define K 2\n")
    assert not rx.is_recorded(src, "v1", manifest)  # an include changed
    (tmp_path / "lib.h").write_text("#define K 1\n")
    src.write_text(src.read_text().replace("-v=105", "-v=106"))
    assert not rx.is_recorded(src, "v1", manifest)  # the options changed
    src.write_text(src.read_text().replace("-v=106", "-v=105"))
    (tmp_path / "p.rxe").write_bytes(b"MindstormsNXT\0\1")
    assert not rx.is_recorded(src, "v1", manifest)  # the executable changed


@needs_nbc
def test_nbc_still_makes_a_committed_rxe_deterministically(tmp_path):
    source = min(rx.sources(), key=lambda p: p.stat().st_size)
    first = rx.compile_rxe(NBC, source, tmp_path / "first.rxe")
    second = rx.compile_rxe(NBC, source, tmp_path / "second.rxe")
    assert first == second, f"nbc wrote different bytes for {source.name} twice: the stale check cannot work"
    assert first == source.with_suffix(".rxe").read_bytes(), f"nbc now makes another {rx.key(source)}; {FIX}"


@needs_nbc
def test_committed_rxe_are_not_stale(tmp_path, nbc_version):
    built_with, manifest = rx.load_manifest()
    if built_with != nbc_version:
        manifest = {}  # another nbc than the one the programs were built with: recompile them all
    todo = [s for s in rx.sources() if s.with_suffix(".rxe").exists() and not rx.is_recorded(s, nbc_version,
                                                                                               manifest)]
    fresh = rx.compile_all(NBC, todo, tmp_path)
    stale = [rx.key(s.with_suffix(".rxe")) for s, new in zip(todo, fresh) if new != s.with_suffix(".rxe").read_bytes()]
    assert not stale, f"stale .rxe (its source changed without a recompile): {stale}; {FIX}"
