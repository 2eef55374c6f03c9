"""Per-robot deployment files (`export --per-robot`) and the file-name sanitiser."""

from __future__ import annotations

import json
import os
import random
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

import rpdstore
from rpdstore.cli import app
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


@settings(max_examples=100, deadline=None)
@given(st.lists(st.text(max_size=40), max_size=30, unique=True), st.randoms())
def test_deployment_names_are_distinct_deterministic_and_inside(
    names: list[str], rnd: random.Random
) -> None:
    out = deployment_names(names, ".db")
    shuffled = list(names)
    rnd.shuffle(shuffled)
    assert deployment_names(shuffled, ".db") == out
    assert len({f.lower() for f in out.values()}) == len(names)  # case-insensitive FS too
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
    assert first.stdout == f"{out}: 4 robot files, 4 written, 0 unchanged\n"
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
