"""Shared test set-up."""

import pytest


@pytest.fixture(autouse=True, scope="session")
def _sb3_logs_in_pytest_tmp(tmp_path_factory):
    """SB3's default logger makes a folder under the system tmp for every `learn` without a
    log folder; keep them in pytest's own tmp instead (also for the subprocesses tests start)."""
    patch = pytest.MonkeyPatch()
    patch.setenv("SB3_LOGDIR", str(tmp_path_factory.mktemp("sb3_logs")))
    yield
    patch.undo()
