"""Post-training data and losses: end-effector states from ``actuators``, the l2,1 action loss.

End-effector (EEF) state of gripper g at frame tau, in the sample's normalized
frame (the stored world pose first taken into the sample's frame, camera or
world, through the inverse of its ``to_world`` pose [Rw | t]; then the loader's
centroid c, radius s and augmentation rotation R)::

    position   (((x - t) @ Rw - c) / s) @ R.T                     3 values
    rotation   first two columns of R @ Rw.T @ Q(quaternion wxyz) 6 values
    closure    as stored, 0 open .. 1 closed                      1 value

:class:`ActuatorTrackDataset` adds them to every sample of
:class:`pz_dataset.torch.PointTrackDataset` as ``eef`` (F, G_max, 10) and
``eef_mask`` (G_max,), zero-padded to the model's slots. The EEF-conditioned
recipe feeds all frames as conditioning tokens; the imitation recipe feeds
frame 0 as proprioception and predicts frames 1..T-1 with the action head.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from pz_dataset.frames import to_frame
from pz_dataset.geometry import quat_to_matrix
from pz_dataset.torch import PointTrackDataset
from reference_model.model import EEF_DIM

__all__ = ["ActuatorTrackDataset", "action_loss", "eef_features"]


def eef_features(actuators: np.ndarray, center: np.ndarray, scale: float,
                 rotation: np.ndarray, to_world: np.ndarray | None = None) -> np.ndarray:
    """EEF states (T, G, 10) float32 of actuators (T, G, 8) [m, wxyz, 0..1, world] in the
    normalized frame of a sample (center (3,) [m], scale [m], rotation (3, 3), and its
    ``to_world`` (4, 4) pose, None for the world frame)."""
    a = np.asarray(actuators, dtype=np.float64)
    R = np.asarray(rotation, dtype=np.float64)
    pos, orient = a[..., :3], quat_to_matrix(a[..., 3:7])  # (T, G, 3), (T, G, 3, 3)
    if to_world is not None:  # world -> the sample's frame
        pose = np.asarray(to_world, dtype=np.float64)
        pos, orient = to_frame(pos, pose), pose[:3, :3].T @ orient
    pos = ((pos - center) / scale) @ R.T  # (T, G, 3)
    rot = R @ orient  # (T, G, 3, 3), R broadcast over (T, G)
    six = rot[..., :, :2].swapaxes(-1, -2).reshape(*a.shape[:-1], 6)  # columns 0 and 1
    return np.concatenate([pos, six, a[..., 7:8]], axis=-1).astype(np.float32)


class ActuatorTrackDataset(PointTrackDataset):
    """:class:`PointTrackDataset` samples plus ``eef`` (F, slots, 10) and ``eef_mask`` (slots,).

    Args:
        path, num_points, **kwargs: as :class:`PointTrackDataset`.
        slots: EEF slots (the model's ``max_cond_tracks``); episodes with more
            actuators raise ValueError, episodes with none too.
    """

    def __init__(self, path: str, num_points: int = 2048, *, slots: int = 3, **kwargs: Any):
        super().__init__(path, num_points=num_points, **kwargs)
        self.slots = slots
        self._actuators: dict[int, np.ndarray] = {}

    def _episode_actuators(self, index: int) -> np.ndarray:
        if index not in self._actuators:
            r = self.reader
            acts = np.asarray(r.ds[index].actuators)[r.frames]  # (F, G, 8)
            if acts.shape[1] == 0 or acts.shape[1] > self.slots:
                eid = r.entries[index]["episode_id"]
                raise ValueError(f"episode {eid} has {acts.shape[1]} actuators; end-effector "
                                 f"recipes need 1..{self.slots}")
            self._actuators[index] = acts
        return self._actuators[index]

    def _eef(self, index: int, center: np.ndarray, scale: float, rot: np.ndarray,
             to_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        acts = self._episode_actuators(index)
        feats = np.zeros((acts.shape[0], self.slots, EEF_DIM), np.float32)
        feats[:, :acts.shape[1]] = eef_features(acts, center, scale, rot, to_world)
        return feats, np.arange(self.slots) < acts.shape[1]

    def __getitem__(self, key: int | tuple[int, int] | list) -> dict[str, torch.Tensor]:
        out = super().__getitem__(key)
        idx = out["index"].numpy()
        center, scale, rot, pose = (out[k].numpy()
                                    for k in ("center", "scale", "rotation", "to_world"))
        if idx.ndim == 0:
            feats, mask = self._eef(int(idx), center, float(scale), rot, pose)
        else:
            pairs = [self._eef(int(i), center[b], float(scale[b]), rot[b], pose[b])
                     for b, i in enumerate(idx)]
            feats = np.stack([p[0] for p in pairs])
            mask = np.stack([p[1] for p in pairs])
        out["eef"] = torch.from_numpy(feats)
        out["eef_mask"] = torch.from_numpy(mask)
        return out


def action_loss(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """l2,1 loss: the mean over real (frame, gripper) rows of the l2 norm of the error.

    pred, target (B, F, G, 10); mask (B, G) bool -> scalar.
    """
    err = (pred.float() - target.float()).norm(dim=-1)  # (B, F, G)
    m = mask[:, None, :].expand_as(err).float()
    return (err * m).sum() / m.sum().clamp_min(1.0)
