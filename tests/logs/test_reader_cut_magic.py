"""A log cut inside its closing magic bytes is a cut log, not a complete one."""

from __future__ import annotations

import pytest

from tests.logs.test_replay import DATA
from tlswarm.logs.reader import CutLogWarning, open_log


@pytest.mark.parametrize("missing", [1, 4, 7, 8])
def test_a_cut_in_the_closing_magic_warns(tmp_path, missing):
    data = (DATA / "golden.mcap").read_bytes()
    path = tmp_path / "cut.mcap"
    path.write_bytes(data[:-missing])
    with pytest.warns(CutLogWarning, match="log cut short"):
        log = open_log(path)
    assert not log.complete
    assert len(log.records) == len(open_log(DATA / "golden.mcap").records)


def test_the_whole_file_is_complete(tmp_path):
    assert open_log(DATA / "golden.mcap").complete
