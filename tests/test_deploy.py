"""Per-robot deployment files (`export --per-robot`) and the file-name sanitiser."""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import unicodedata
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Literal

import pytest
from helpers import ok, one_error, rpd_file
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner, Result

import rpdstore
from rpdstore.atomic import TEMP_PATTERN
from rpdstore.cli import app
from rpdstore.deploy import PartialDeployError
from rpdstore.errors import EditedLinkedFileError, ExportError
from rpdstore.filenames import MAX_STEM_BYTES, deployment_names, inside, safe_stem
from rpdstore.importers.csimpledb.files import read_legacy

LEGACY = Path(__file__).parent / "fixtures" / "legacy"
SEED = LEGACY / "seed_example.db"
EXTRA = LEGACY / "extra_tables.db"


def rpd(path: Path, robots: list[str], extra: str = "") -> Path:
    """A small legacy XML file: each robot with one parameter and one module table."""
    esc = {"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&apos;"}

    def x(s: str) -> str:
        return "".join(esc.get(c, c) for c in s)

    tables = ['<table name="RPD_list"><fields><robot_name/></fields>']
    tables += [f"<record><robot_name>{x(r)}</robot_name></record>" for r in robots]
    tables.append("</table>")
    for r in robots:
        tables.append(
            f'<table name="{x(r)}:global_params"><fields><param/><value/></fields>'
            f"<record><param>model</param><value>{x(r)}-model{extra}</value></record></table>"
            f'<table name="{x(r)}:HAD_GPS:0"><fields><config/></fields>'
            f"<record><config>[gps]\nbaud = 9600</config></record></table>"
        )
    body = "".join(tables)
    path.write_text(
        f'<?xml version="1.0" encoding="utf-8"?>\n<CSimpleDatabase-MRPT-Object>{body}'
        "</CSimpleDatabase-MRPT-Object>\n"
    )
    return path


# -- the sanitiser ----------------------------------------------------------------------


@settings(max_examples=300, deadline=None)
@given(st.text(min_size=0, max_size=300))
def test_safe_stem_is_a_plain_file_name(name: str) -> None:
    stem = safe_stem(name)
    assert stem and "/" not in stem and "\\" not in stem and "\0" not in stem
    assert not stem.startswith(".") and stem not in (".", "..")
    assert len(stem.encode("utf-8")) <= MAX_STEM_BYTES + 1
    assert all(c.isalnum() or c in "-_.+@" for c in stem)
    assert stem.partition(".")[0].lower() not in {"con", "prn", "aux", "nul", "com1", "lpt1"}


def _simple_upper(s: str) -> str:
    """Code point by code point, as NTFS's upcase table (``ß`` stays ``ß``)."""
    return "".join(c.upper() if len(c.upper()) == 1 else c for c in s)


def _nf(form: Literal["NFC", "NFD", "NFKC"], s: str) -> str:
    return unicodedata.normalize(form, s)


#: How real file systems compare names: case-folded (ext4 casefold, APFS after
#: normalising), upper-cased (NTFS, per code point), after NFC or NFD (macOS).
FS_KEYS: tuple[Callable[[str], str], ...] = (
    lambda f: _nf("NFC", _nf("NFC", f).casefold()),
    lambda f: _nf("NFD", _nf("NFD", f).casefold()),
    lambda f: _nf("NFC", f).upper(),
    lambda f: _nf("NFD", f).upper(),
    lambda f: _simple_upper(_nf("NFC", f)),
    lambda f: _simple_upper(_nf("NFD", f)),
    lambda f: _nf("NFKC", _nf("NFKC", f).casefold()),
)
#: Pairs each of which is one file name on macOS or Windows (or both).
CONFUSABLE = [
    ("s", "ſ"),  # long s
    ("μ", "µ"),  # Greek mu, micro sign
    ("σ", "ς"),  # sigma, final sigma
    ("K", "K"),  # Kelvin sign
    ("Å", "Å"),  # Angstrom sign
    ("ﬁ", "fi"),  # ligature
    ("café", "café"),  # NFC, NFD
    ("straße", "STRASSE"),
    ("ı", "I"),  # dotless i upper-cases to I
]
# Characters that fold, normalise or case-map into others: where collisions live.
_TRICKY = st.sampled_from(
    sorted({c for pair in CONFUSABLE for name in pair for c in name} | set("SsIiAaEé~_"))
)
_NAMES = st.text(st.one_of(_TRICKY, st.characters()), max_size=12)


@settings(max_examples=300, deadline=None)
@given(st.lists(_NAMES, max_size=30, unique=True), st.randoms())
def test_deployment_names_are_one_file_each_on_every_file_system(
    names: list[str], rnd: random.Random
) -> None:
    out = deployment_names(names, ".bin.gz")
    shuffled = list(names)
    rnd.shuffle(shuffled)
    assert deployment_names(shuffled, ".bin.gz") == out
    for key in FS_KEYS:
        assert len({key(f) for f in out.values()}) == len(names), key
    folder = Path(tempfile.gettempdir())
    for f in out.values():
        assert inside(folder, f).parent == folder.resolve()


def test_confusable_names_get_distinct_tagged_files(tmp_path: Path, store_url: str) -> None:
    names = [n for pair in CONFUSABLE for n in pair]
    out = tmp_path / "d"
    with rpdstore.open_store(store_url) as store:
        store.import_file(rpd(tmp_path / "f.db", names))
        assert sorted(store.robots()) == sorted(names)
        files = store.export_per_robot(out)
    by_robot = {f.robot: f.path.name for f in files}
    for a, b in CONFUSABLE:  # both tagged: neither name is favoured
        assert "~" in by_robot[a] and "~" in by_robot[b], (a, b)
    for key in FS_KEYS:
        assert len({key(p.name) for p in out.iterdir()}) == len(names), key
    for f in files:  # each file is its own robot's
        listed = read_legacy(f.path).document.table("RPD_list")
        assert listed is not None and [r[0] for r in listed.records] == [f.robot]


@settings(max_examples=100, deadline=None)
@given(st.lists(st.text(max_size=40), max_size=30, unique=True), st.randoms())
def test_deployment_names_are_distinct_deterministic_and_inside(
    names: list[str], rnd: random.Random
) -> None:
    out = deployment_names(names, ".db")
    shuffled = list(names)
    rnd.shuffle(shuffled)
    assert deployment_names(shuffled, ".db") == out
    for key in FS_KEYS:  # one file each on case- and normalisation-insensitive file systems
        assert len({key(f) for f in out.values()}) == len(names), key
    folder = Path(tempfile.gettempdir())
    for f in out.values():
        assert f.endswith(".db")
        assert inside(folder, f).parent == folder.resolve()


def test_hostile_names_stay_inside(tmp_path: Path) -> None:
    names = ["../../etc/passwd", "/abs", "a/b", "a_b", "..", ".", "CON", "nul.txt", "x\0y", ""]
    out = deployment_names(names, ".db")
    assert out["a_b"] != out["a/b"]
    assert out["CON"].startswith("CON_") and out["nul.txt"].startswith("nul_")
    for f in out.values():
        assert inside(tmp_path, f).parent == tmp_path.resolve()
    with pytest.raises(ExportError, match="would leave the folder"):
        inside(tmp_path, "../x.db")


def test_plain_names_are_kept() -> None:
    assert deployment_names(["Picasso", "Müller-Ñandú", "R00001"], ".bin") == {
        "Picasso": "Picasso.bin",
        "Müller-Ñandú": "Müller-Ñandú.bin",
        "R00001": "R00001.bin",
    }


# -- export --per-robot -----------------------------------------------------------------


def test_each_file_holds_and_selects_its_own_robot(
    tmp_path: Path, store_url: str, new_store: Callable[[str], str]
) -> None:
    out = tmp_path / "deploy"
    with rpdstore.open_store(store_url) as store:
        store.import_file(SEED)
        store.import_file(EXTRA, on_conflict="skip")
        files = store.export_per_robot(out)
        names = store.robots()
        store.export_file(tmp_path / "all.db")
    everything = json.loads(read_legacy(tmp_path / "all.db").document.to_json())
    assert sorted(f.robot for f in files) == sorted(names)
    assert sorted(p.name for p in out.iterdir()) == sorted(f"{n}.db" for n in names)
    for f in files:
        doc = json.loads(read_legacy(f.path).document.to_json())
        assert doc["RPD_list"]["records"] == [[f.robot]]
        assert doc["selected_RPD"]["records"] == [[f.robot]]
        own = {t: v for t, v in everything.items() if t.startswith(f.robot + ":")}
        assert {t: v for t, v in doc.items() if t not in ("RPD_list", "selected_RPD")} == own
        with rpdstore.open_store(new_store(f.robot)) as one:
            one.import_file(f.path)
            assert one.robot_name() == f.robot


def test_robot_bound_opaque_tables_travel_unbound_ones_do_not(
    tmp_path: Path, store_url: str
) -> None:
    with rpdstore.open_store(store_url) as store:
        store.import_file(EXTRA)
        files = {f.robot: f.path for f in store.export_per_robot(tmp_path / "d")}
    tables = json.loads(read_legacy(files["Picasso"]).document.to_json())
    assert "Picasso:notes" in tables  # kept verbatim, bound to Picasso
    assert "calibration_offsets" not in tables  # bound to no robot: not deployed


def test_unchanged_files_are_not_rewritten(tmp_path: Path, store_url: str) -> None:
    out = tmp_path / "d"
    src = rpd(tmp_path / "f.db", ["A", "B", "C"])
    with rpdstore.open_store(store_url) as store:
        store.import_file(src)
        assert all(f.written for f in store.export_per_robot(out, fmt="gzip"))
        stamps = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
        assert not any(f.written for f in store.export_per_robot(out, fmt="gzip"))
        assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == stamps
        rpd(src, ["A", "B", "C"], extra="-v2")  # every robot changes
        store.import_file(src, on_conflict="replace")
        changed = store.export_per_robot(out, fmt="gzip", robots=["B"])
    assert [(f.robot, f.written) for f in changed] == [("B", True)]
    assert sorted(p.name for p in out.iterdir()) == ["A.bin.gz", "B.bin.gz", "C.bin.gz"]
    assert not list(out.glob(".*"))  # no temporary files left


def test_linked_files_edited_on_the_robot_are_not_overwritten_without_force(
    tmp_path: Path, store_url: str
) -> None:
    """A deployment file synced once and edited since: its edits would be lost."""
    out = tmp_path / "d"
    with rpdstore.open_store(store_url) as store:
        store.import_file(rpd(tmp_path / "f.db", ["A", "B"]))
        store.export_per_robot(out)
        store.sync([out])  # links d/A.db and d/B.db
        store.set_param("wheels", "8", robots=["A", "B"])
        edited = out / "A.db"
        edited.write_bytes(edited.read_bytes().replace(b"</value>", b"-edited</value>", 1))
        before = {p.name: p.read_bytes() for p in out.iterdir()}
        with pytest.raises(EditedLinkedFileError, match=r"A\.db"):
            store.export_per_robot(out)
        assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # none written
        written = store.export_per_robot(out, force=True)
    assert [(f.robot, f.written) for f in written] == [("A", True), ("B", True)]
    assert b"-edited" not in edited.read_bytes()


def test_linked_files_unchanged_since_their_sync_are_redeployed(
    tmp_path: Path, store_url: str
) -> None:
    out = tmp_path / "d"
    with rpdstore.open_store(store_url) as store:
        store.import_file(rpd(tmp_path / "f.db", ["A"]))
        store.export_per_robot(out)
        store.sync([out])
        store.set_param("wheels", "8", robots=["A"])
        assert [f.written for f in store.export_per_robot(out)] == [True]
    assert b"<value>8</value>" in (out / "A.db").read_bytes()


def test_hostile_robot_names_cannot_escape(tmp_path: Path, store_url: str) -> None:
    out = tmp_path / "d"
    out.mkdir()
    evil = ["../escape", "a/b", "CON", ".hidden"]
    with rpdstore.open_store(store_url) as store:
        store.import_file(rpd(tmp_path / "f.db", evil))
        files = store.export_per_robot(out)
    assert {f.robot for f in files} == set(evil)
    assert all(f.path.parent == out.resolve() for f in files)
    outside = [n for n in os.listdir(tmp_path) if not n.startswith("store.sqlite")]
    assert sorted(outside) == ["d", "f.db"]
    for f in files:
        doc = read_legacy(f.path).document
        assert [r[0] for r in (doc.table("RPD_list") or doc.tables[0]).records] == [f.robot]


def test_cli_per_robot(tmp_path: Path, store_url: str) -> None:
    runner = CliRunner()
    db = store_url
    assert runner.invoke(app, ["--db", db, "import", str(SEED)]).exit_code == 0
    out = tmp_path / "deploy"
    first = runner.invoke(app, ["--db", db, "export", "--per-robot", str(out), "-f", "binary"])
    assert first.exit_code == 0, first.output
    assert first.stdout == f"{out}: 4 robot files, 4 written (all or nothing), 0 unchanged\n"
    again = runner.invoke(app, ["--db", db, "export", "--per-robot", str(out), "-f", "binary"])
    assert again.stdout == f"{out}: 4 robot files, 0 written, 4 unchanged\n"
    for args in (
        ["export"],
        ["export", str(tmp_path / "x.db"), "--per-robot", str(out)],
        ["export", "--per-robot", str(out), "--select", "Picasso"],
    ):
        bad = runner.invoke(app, ["--db", db, *args])
        assert bad.exit_code == 2 and bad.stderr.count("\n") == 1, (args, bad.stderr)
    file_in_the_way = tmp_path / "file"
    file_in_the_way.write_text("x")
    bad = runner.invoke(app, ["--db", db, "export", "--per-robot", str(file_in_the_way)])
    assert bad.exit_code == 1 and "not a folder" in bad.stderr
    shutil.rmtree(out)


def test_a_deployment_file_that_is_a_symlink_is_refused(tmp_path: Path) -> None:
    # Deployment files are written only inside DIR: never through a link out of it.
    runner = CliRunner()
    db = str(tmp_path / "s.sqlite")
    assert runner.invoke(app, ["--db", db, "import", str(SEED)]).exit_code == 0
    out = tmp_path / "deploy"
    out.mkdir()
    elsewhere = tmp_path / "elsewhere.db"
    elsewhere.write_text("keep me")
    (out / "Picasso.db").symlink_to(elsewhere)
    r = runner.invoke(app, ["--db", db, "export", "--per-robot", str(out)])
    assert r.exit_code == 1 and "symbolic link" in r.stderr and r.stderr.count("\n") == 1
    assert elsewhere.read_text() == "keep me"


# -- all or nothing ---------------------------------------------------------------------


def fleet_file(path: Path, version: str, *, odd: str | None = None) -> Path:
    """54 robots R00..R53 in a binary file (which holds any name); robot 12 named ``odd``."""
    robots = [f"R{i:02d}" for i in range(54)]
    if odd is not None:
        robots[12] = odd
    params = {r: [("model", f"{r.replace(chr(0), '?')}-v{version}")] for r in robots}
    return rpd_file(path, robots, params=params, binary=True)


def snapshot(folder: Path) -> dict[str, bytes | None]:
    """Every entry of ``folder`` (temporary files too) and its bytes (None: not a file)."""
    return {p.name: p.read_bytes() if p.is_file() else None for p in folder.iterdir()}


def deployed(tmp_path: Path) -> tuple[str, Path, dict[str, bytes | None]]:
    """A store of 54 robots deployed as XML, then changed: every file would be rewritten."""
    db = str(tmp_path / "s.sqlite")
    out = tmp_path / "deploy"
    ok(run("--db", db, "import", str(fleet_file(tmp_path / "v1.bin", "1"))))
    ok(run("--db", db, "export", "--per-robot", str(out)))
    before = snapshot(out)
    assert len(before) == 54
    ok(run("--db", db, "import", str(fleet_file(tmp_path / "v2.bin", "2")), "--replace"))
    return db, out, before


def run(*args: str) -> Result:
    return CliRunner().invoke(app, list(args))


def test_a_name_the_format_cannot_hold_writes_no_file(tmp_path: Path) -> None:
    """Robot 13 of 54 has a NUL in its name (binary holds it, XML cannot): before, the
    first 12 files were written when the run stopped; now every robot is encoded and
    every file written to a temporary name before any is renamed."""
    db = str(tmp_path / "s.sqlite")
    out = tmp_path / "deploy"
    ok(run("--db", db, "import", str(fleet_file(tmp_path / "f.bin", "1", odd="R12\0x"))))
    line = one_error(run("--db", db, "export", "--per-robot", str(out)))
    assert "NUL byte" in line and line.endswith("; no file changed")
    assert snapshot(out) == {}  # no file, no temporary file
    ok(run("--db", db, "export", "--per-robot", str(out), "-f", "binary"))  # binary can
    assert len(snapshot(out)) == 54


def test_a_failed_run_leaves_every_old_file(tmp_path: Path) -> None:
    db, out, before = deployed(tmp_path)
    ok(
        run(
            "--db",
            db,
            "import",
            str(fleet_file(tmp_path / "v3.bin", "3", odd="R12\0x")),
            "--replace",
        )
    )
    line = one_error(run("--db", db, "export", "--per-robot", str(out)))
    assert "NUL byte" in line and line.endswith("; no file changed")
    assert snapshot(out) == before


@pytest.mark.parametrize("obstacle", ["folder", "fifo"])
def test_a_target_that_is_no_file_is_found_before_any_write(tmp_path: Path, obstacle: str) -> None:
    db, out, before = deployed(tmp_path)
    in_the_way = out / "R30.db"
    in_the_way.unlink()
    before["R30.db"] = None
    if obstacle == "folder":
        in_the_way.mkdir()
    else:
        os.mkfifo(in_the_way)  # reading it would block: it must not be read
    line = one_error(run("--db", db, "export", "--per-robot", str(out)))
    assert line.startswith(f"error: {in_the_way.resolve()}: is ")
    assert line.endswith("; no file changed")
    assert snapshot(out) == before


_KILLED_BEFORE_THE_RENAMES = """
import os, signal, sys
import rpdstore, rpdstore.deploy
rpdstore.deploy._rename_all = lambda folder, moves: os.kill(os.getpid(), signal.SIGKILL)
with rpdstore.open_store(sys.argv[1]) as store:
    store.export_per_robot(sys.argv[2])
"""


def test_temporary_files_of_a_killed_run_are_removed_by_the_next(tmp_path: Path) -> None:
    db, out, before = deployed(tmp_path)
    killed = subprocess.run(
        [sys.executable, "-c", _KILLED_BEFORE_THE_RENAMES, db, str(out)], check=False
    )
    assert killed.returncode == -signal.SIGKILL
    left = {n: b for n, b in snapshot(out).items() if n not in before}
    assert len(left) == 54 and all(TEMP_PATTERN.fullmatch(n) for n in left)
    assert {n: b for n, b in snapshot(out).items() if n in before} == before  # all old
    # Names like ours but not ours stay: only the exact pattern, regular files only.
    look_alikes = [".R00.db.tmp", ".R00.db.rpdstore-abc.tmp", "R00.db.rpdstore-abcdefgh.tmp"]
    for name in look_alikes:
        (out / name).write_text("not ours")
    (out / ".R01.db.rpdstore-linkedto.tmp").symlink_to(tmp_path / "v1.bin")
    (out / ".R02.db.rpdstore-a_folder.tmp").mkdir()
    assert ok(run("--db", db, "export", "--per-robot", str(out))).endswith(
        "54 written (all or nothing), 0 unchanged\n"
    )
    now = snapshot(out)
    assert sorted(n for n in now if n not in before) == sorted(
        [*look_alikes, ".R01.db.rpdstore-linkedto.tmp", ".R02.db.rpdstore-a_folder.tmp"]
    )
    assert all(now[n] != before[n] and b"-v2" in (now[n] or b"") for n in before)  # all new


def test_a_single_export_removes_its_own_stale_temporary_files(tmp_path: Path) -> None:
    db = str(tmp_path / "s.sqlite")
    ok(run("--db", db, "import", str(SEED)))
    stale = tmp_path / ".out.db.rpdstore-k1lled_x.tmp"
    other = tmp_path / ".other.db.rpdstore-k1lled_x.tmp"  # another file's: not this run's
    stale.write_text("half")
    other.write_text("half")
    ok(run("--db", db, "export", str(tmp_path / "out.db")))
    assert not stale.exists() and other.exists()


@contextmanager
def unwritable(folder: Path) -> Iterator[None]:
    """``folder`` refuses new entries: mode 0555, or for root (whom modes do not stop)
    the immutable attribute (skipped where chattr cannot set it)."""
    if os.geteuid() != 0:
        folder.chmod(0o555)
        try:
            yield
        finally:
            folder.chmod(0o755)
        return
    chattr = shutil.which("chattr")
    if chattr is None or subprocess.run([chattr, "+i", str(folder)], check=False).returncode:
        pytest.skip("running as root, and chattr +i is not available here")
    try:
        yield
    finally:
        subprocess.run([chattr, "-i", str(folder)], check=True)


def test_an_unwritable_folder_changes_no_file(tmp_path: Path) -> None:
    db, out, before = deployed(tmp_path)
    with unwritable(out):
        line = one_error(run("--db", db, "export", "--per-robot", str(out)))
        assert "cannot write" in line and line.endswith("; no file changed")
    assert snapshot(out) == before


_FULL_DISK = """
import resource, sys
from rpdstore.cli import app
resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv[1]), int(sys.argv[1])))
app(sys.argv[2:])
"""


def test_a_full_disk_half_way_changes_no_file(tmp_path: Path) -> None:
    """A file size limit (RLIMIT_FSIZE) as a full disk: robot R40's file cannot be
    written, after the temporary files of R00..R39 were."""
    db, out, before = deployed(tmp_path)
    big = [("model", "R40-v3"), ("notes", "x" * 300_000)]
    robots = [f"R{i:02d}" for i in range(54)]
    params = {r: [("model", f"{r}-v3")] for r in robots} | {"R40": big}
    src = rpd_file(tmp_path / "v3.bin", robots, params=params, binary=True)
    ok(run("--db", db, "import", str(src), "--replace"))
    limit = str(200_000)
    r = subprocess.run(
        [sys.executable, "-c", _FULL_DISK, limit, "--db", db, "export", "--per-robot", str(out)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert r.returncode == 1 and r.stderr.count("\n") == 1, r.stderr
    assert "R40.db: cannot write: File too large" in r.stderr
    assert r.stderr.endswith("; no file changed\n")
    assert snapshot(out) == before


def test_a_rename_failing_half_way_names_the_files_renamed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Renames fail only if the folder changes under the run: here a folder appears at
    the third target just before its rename."""
    db, out, before = deployed(tmp_path)
    real = os.replace
    calls: list[str] = []

    def replace(src: str | os.PathLike[str], dst: str | os.PathLike[str]) -> None:
        calls.append(Path(dst).name)
        if len(calls) == 3:
            Path(dst).unlink()
            Path(dst).mkdir()
        real(src, dst)

    monkeypatch.setattr(os, "replace", replace)
    with rpdstore.open_store(db) as store, pytest.raises(PartialDeployError) as e:
        store.export_per_robot(out)
    monkeypatch.undo()
    assert str(e.value) == (
        f"{(out / 'R02.db').resolve()}: cannot rename into place: Is a directory; "
        "2 files renamed before it are new (R00.db, R01.db), the other 52 old"
    )
    now = snapshot(out)
    assert sorted(n for n in before if now[n] != before[n]) == ["R00.db", "R01.db", "R02.db"]
    assert now["R02.db"] is None  # the folder that got in the way
    assert set(now) == set(before)  # no temporary file left
