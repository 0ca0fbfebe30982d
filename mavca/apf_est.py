"""APF-CATF on estimated depth (beyond the paper, issue #34): the baseline given only RGB.

In Table I APF-CATF reads the ground-truth depth image while the policy sees only the RGB
frame. Here APF-CATF flies on the depth that the policy's own frozen encoder estimates from
that frame, so both methods see the same thing:

1. the encoder maps the RGB frame (36x64 for the cpu policy) to its 9x16 proximity grid p;
2. each cell reads as depth d = 20 (1 - p) m; a cell at proximity 0 (nothing within 20 m)
   reads as the far plane, i.e. no obstacle;
3. nearest-neighbour expansion: every pixel of a cell's block gets the cell's depth, at the
   resolution of the RGB frame itself (4x4 pixels per cell, same camera intrinsics);
4. `baseline.APFCATF`, unchanged, with the paper's gains.

The frame's resolution is enough: the expansion adds no information (a cell is one depth
whatever the pixel count), and at 36x64 (f_x = 32 px) neighbouring rays at depth d are d/32 m
apart, under the 0.25 m voxel edge up to 8 m, beyond the keep-out radius delta_2 = 5 m. 144x256
only samples the same flat patches more densely, with 16 times the points (on 120 frames of
TL1 and the empty corridor dist_min differed by at most 0.15 m between the two).

What the estimate loses against the ground-truth image:
- per-cell minimum: the encoder was fitted to the minimum depth over each cell, so the whole
  cell reads as its nearest point. Obstacles grow to fill their cells (one cell is about 6 deg
  square), an opening narrower than a cell closes, and the floor, walls and ceiling move
  inwards (a floor cell's upper rays take its lowest ray's depth: ~0.3 m higher at 3 m).
  Every pixel moves nearer along its own ray, so where the grid is right dist_min is never
  larger than on true depth: the field is more cautious, and may see a wall in a gap.
- coarse and flat: 144 depths per frame instead of 36,864, each a fronto-parallel patch; a
  surface's slope within a cell and obstacles hidden behind a nearer one in the same cell are
  gone.
- the encoder's errors: a cell predicted far (a false far) hides an obstacle from the field
  altogether, a false near pushes the MAV away from nothing.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch as th

from mavca import paper
from mavca.baseline import APFCATF
from mavca.policy import DepthEncoder, policy_encoder, to_nchw

DEPTH_MAX = 20.0  # [m] depth at proximity 0: the encoder's training range (profile depth_max)


def proximity_to_depth(
    proximity: np.ndarray,
    image_size: tuple[int, int],
    depth_max: float = DEPTH_MAX,
    far: float = paper.CAMERA_FAR,
) -> np.ndarray:
    """A z-depth image (H, W) float32 from a proximity grid (rows, cols): d = depth_max (1 - p)
    in every pixel of the cell's block (H / rows x W / cols).

    p is clipped to [0, 1]; a cell at p <= 0 reads `far` (no obstacle), and depths are kept at
    least the near plane (a cell at p >= 1 is touching, not a dropped pixel at 0 m).
    """
    p = np.asarray(proximity, dtype=np.float64)
    if p.ndim != 2:
        raise ValueError(f"proximity must be a 2-D (rows, cols) grid, got shape {p.shape}")
    (rows, cols), (h, w) = p.shape, image_size
    if h % rows or w % cols:
        raise ValueError(f"image size {(h, w)} is not a multiple of the grid {(rows, cols)}")
    depth = depth_max * (1.0 - np.clip(p, 0.0, 1.0))
    depth = np.where(p <= 0.0, far, np.maximum(depth, paper.CAMERA_NEAR))
    return np.repeat(np.repeat(depth, h // rows, axis=0), w // cols, axis=1).astype(np.float32)


class EstimatedDepthAPF:
    """APF-CATF (`baseline.APFCATF`) on the depth `encoder` estimates from `obs["image"]`.

    Needs only the env's RGB frame, at the encoder's image size (HWC uint8); a depth image in
    `obs` is ignored. `act`, `reset` and `last` are APFCATF's (`last` adds nothing), so
    `evaluation.fly_trial` flies it as it flies APF-CATF. `apf_kwargs` go to APFCATF.
    """

    def __init__(self, encoder: DepthEncoder, depth_max: float = DEPTH_MAX, **apf_kwargs) -> None:
        self.encoder = encoder.eval()
        self.depth_max = depth_max
        self.apf = APFCATF(**apf_kwargs)

    @classmethod
    def from_policy(cls, model: Any, **kwargs) -> EstimatedDepthAPF:
        """With the frozen encoder of an SB3 policy (`policy_encoder`)."""
        return cls(policy_encoder(model), **kwargs)

    @property
    def last(self) -> dict:
        return self.apf.last

    def reset(self) -> None:
        self.apf.reset()

    def proximity(self, image: np.ndarray) -> np.ndarray:
        """The encoder's proximity grid (rows, cols) of one HWC uint8 frame."""
        with th.no_grad():
            x = to_nchw(th.as_tensor(np.asarray(image)[None]), channels_first=False)
            return self.encoder(x)[0].numpy()

    def estimate_depth(self, image: np.ndarray) -> np.ndarray:
        """The depth image (H, W) APF-CATF flies on, at the frame's own resolution."""
        return proximity_to_depth(self.proximity(image), image.shape[:2], self.depth_max)

    def act(self, obs: Mapping[str, np.ndarray], info: Mapping) -> np.ndarray:
        """One control step from the RGB frame: the action u / j_max in [-1, 1]^3."""
        return self.apf.act({"depth": self.estimate_depth(obs["image"])}, info)
