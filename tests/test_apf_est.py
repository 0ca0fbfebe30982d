"""APF-CATF on estimated depth: the expansion, RGB only, a flight with the shipped encoder."""

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch as th

from mavca import evaluation, paper
from mavca.apf_est import EstimatedDepthAPF, policy_encoder, proximity_to_depth
from mavca.baseline import APFCATF

ROOT = Path(__file__).resolve().parents[1]
POLICY = ROOT / "data" / "models" / "cpu" / "policy.zip"
FAR, NEAR = paper.CAMERA_FAR, paper.CAMERA_NEAR


class FixedGrid(th.nn.Module):
    """A stand-in encoder: the same proximity grid for every frame."""

    def __init__(self, grid: np.ndarray) -> None:
        super().__init__()
        self.grid = th.as_tensor(grid, dtype=th.float32)

    def forward(self, x: th.Tensor) -> th.Tensor:
        return self.grid.expand(len(x), *self.grid.shape)


def test_proximity_to_depth_fills_each_block_with_its_cells_depth():
    p = np.array([[0.0, 0.5, 1.0], [0.25, -0.1, 1.2]])
    depth = proximity_to_depth(p, (4, 6))  # 2 x 2 pixels per cell
    cells = np.array([[FAR, 10.0, NEAR], [15.0, FAR, NEAR]], np.float32)
    expected = np.array([[c for c in row for _ in range(2)] for row in cells for _ in range(2)])
    assert depth.dtype == np.float32 and depth.shape == (4, 6)
    np.testing.assert_array_equal(depth, expected)
    with pytest.raises(ValueError, match="multiple of the grid"):
        proximity_to_depth(p, (5, 6))


def test_apf_est_is_apf_catf_on_the_expanded_depth():
    rng = np.random.default_rng(0)
    grid = rng.uniform(0.0, 0.9, (9, 16))
    grid[:4] = 0.0  # the upper rows see nothing
    controller = EstimatedDepthAPF(FixedGrid(grid))
    info = dict(
        position=np.array([0.0, 0.3, 1.5]),
        reference=np.zeros(3),
        v_d=np.array([2.0, 0.0, 0.0]),
        velocity=np.array([2.0, 0.0, 0.0]),
        acceleration=np.zeros(3),
        rotation=np.eye(3),
        fov_deg=paper.FOV_DEG,
    )
    image = np.zeros((36, 64, 3), np.uint8)
    truth = {"depth": np.full((36, 64), 1.0, np.float32)}  # a depth in obs is not read
    action = controller.act({"image": image, **truth}, info)
    reference = APFCATF().act({"depth": proximity_to_depth(grid, (36, 64))}, info)
    np.testing.assert_array_equal(action, reference)
    assert controller.last["mode"] in ("track", "avcfff") and controller.last["n_voxels"] > 0


def test_apf_est_never_asks_the_env_for_depth(monkeypatch):
    from mavca.render import Renderer

    asked = []
    real = Renderer.render

    def render(self, *args, depth=False, **kwargs):
        asked.append(depth)
        return real(self, *args, depth=depth, **kwargs)

    monkeypatch.setattr(Renderer, "render", render)
    env = evaluation.make_env("apf_est", "empty", 2.0, (36, 64))
    assert "depth" not in env.observation_space.spaces
    controller = EstimatedDepthAPF(FixedGrid(np.zeros((9, 16))))
    obs, info = env.reset(seed=0)
    for _ in range(3):
        obs, *_, info = env.step(controller.act(obs, info))
        assert "depth" not in obs
    env.close()
    assert asked and not any(asked)


def test_a_policy_without_a_depth_encoder_is_refused():
    model = SimpleNamespace(policy=SimpleNamespace(actor=SimpleNamespace(features_extractor=None)))
    with pytest.raises(ValueError, match="frozen depth encoder"):
        policy_encoder(model)


def test_an_unknown_method_names_the_valid_ones():
    with pytest.raises(ValueError, match="'apf', 'sac', 'apf_est'") as err:
        evaluation.check_method("apf_gt")
    assert "\n" not in str(err.value)
    with pytest.raises(ValueError, match="'apf_est' needs policy="):
        evaluation.run_trials("apf_est", "empty", 2.0, n_trials=1, progress=False)


@pytest.fixture(scope="module")
def shipped():
    return evaluation.load_policy(POLICY)


def test_apf_est_flies_the_empty_corridor_with_the_shipped_encoder(shipped, tmp_path):
    rows = evaluation.run_trials(
        "apf_est", "empty", 2.0, n_trials=1, policy=shipped, out_dir=tmp_path, progress=False
    )
    assert rows.method.tolist() == ["apf_est"] and rows.success.tolist() == [1]
    traj = evaluation.load_trajectory(
        evaluation.trajectory_path(tmp_path, "apf_est", "empty", 2.0, 0)
    )
    assert len(traj["dist_min"]) == rows.steps[0] and np.isfinite(traj["dist_min"]).all()


def test_a_new_encoder_changes_the_config(shipped, tmp_path, monkeypatch):
    """The fingerprint carries the policy's digest: another encoder flies the cells again."""
    monkeypatch.setattr(evaluation, "_execute", lambda *args, **kwargs: None)  # plan only

    def config():
        evaluation.run_trials("apf_est", "TL1", 2.0, 1, policy=shipped, out_dir=tmp_path,
                              progress=False)  # fmt: skip
        return json.loads((tmp_path / evaluation.MANIFEST).read_text())["cells"][0]["config"]

    before = config()
    weight = next(policy_encoder(shipped).parameters())
    with th.no_grad():
        weight.add_(1e-3)
    try:
        assert config() != before
    finally:
        with th.no_grad():
            weight.sub_(1e-3)
