"""`tlswarm view` writes the same bytes for the same log, and rrd_normal changes only ids."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.logs.test_golden import GOLDEN_MCAP
from tests.logs.test_replay import tlswarm
from tlswarm.logs import rerun_export
from tlswarm.logs.reader import open_log

rr = pytest.importorskip("rerun")
pa = pytest.importorskip("pyarrow")

_IDS = ("rerun.controls.RowId", "log_time")


def _content(path: Path) -> dict[str, list[str]]:
    """Entity -> its rows without rerun's ids, as sorted text (chunk order is not content)."""
    reader = rr.chunk.RrdReader(path)
    out: dict[str, list[str]] = {}
    for chunk in reader.stream():
        batch = chunk.to_record_batch()
        keep = [n for n in batch.schema.names if n not in _IDS]
        rows = pa.Table.from_batches([batch]).select(keep).to_pylist()
        out.setdefault(chunk.entity_path, []).extend(repr(sorted(r.items())) for r in rows)
    return {entity: sorted(rows) for entity, rows in out.items()}


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_two_exports_are_byte_identical(tmp_path: Path) -> None:
    first, second = tmp_path / "a.rrd", tmp_path / "sub" / "b.rrd"
    second.parent.mkdir()
    for out in (first, second):
        done = tlswarm("view", str(GOLDEN_MCAP), "-o", str(out))
        assert done.returncode == 0, done.stderr
        assert done.stderr == ""  # no footer warning from rerun on the command line
    assert first.read_bytes() == second.read_bytes()


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_normalising_changes_only_ids(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    log = open_log(GOLDEN_MCAP)
    rerun_export.export_rerun(log, tmp_path / "normal.rrd")
    monkeypatch.setattr(rerun_export, "normalise", lambda path, recording_id: None)
    rerun_export.export_rerun(log, tmp_path / "raw.rrd")
    raw, normal = tmp_path / "raw.rrd", tmp_path / "normal.rrd"
    assert raw.read_bytes() != normal.read_bytes()  # rerun's own ids differ...
    assert _content(normal) == _content(raw)  # ...and nothing else does
    reader = rr.chunk.RrdReader(normal)
    assert [s.application_id for s in reader.recordings()] == ["tlswarm"]
    assert reader.blueprints()


def test_a_missing_folder_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "nope" / "x.rrd"
    done = tlswarm("view", str(GOLDEN_MCAP), "-o", str(out))
    assert done.returncode == 2
    assert done.stderr.strip() == (
        f"tlswarm view: cannot write {out}: the folder {out.parent} does not exist"
    )
    assert not out.parent.exists()
