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


@pytest.fixture(scope="session")
def smoke_policy(tmp_path_factory):
    """A warm-started smoke policy (pixel SAC with a frozen depth encoder) and its profile,
    shared by the tests that refit a trained student's actor (adapt, ranking)."""
    from test_imitation import _profile  # tests/, on sys.path as pytest runs them

    from mavca import imitation

    prof = _profile()  # the smoke profile with a tiny warm start
    out = tmp_path_factory.mktemp("warm")
    imitation.warm_start(prof, out, log=lambda *_: None)
    return prof, out / "warm_policy.zip"
