"""The fuzz suite's shared input: one real log per session, damaged by the generators."""

from __future__ import annotations

import pytest

from tests.fuzz.session_log import golden, make_log


@pytest.fixture(scope="session")
def fuzz_context(tmp_path_factory: pytest.TempPathFactory) -> dict[str, bytes]:
    return {"log": make_log(tmp_path_factory.mktemp("fuzzlog")), "golden": golden()}
