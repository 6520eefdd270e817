"""Mask error against a reference: IoU, precision, recall, BER, largest boundary error."""

from __future__ import annotations

import numpy as np

try:
    from scipy.ndimage import distance_transform_edt
except ImportError:  # pragma: no cover - scipy is installed here; skimage itself needs scipy
    distance_transform_edt = None


def _nearest_distance(points: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Brute-force fallback: distance from each point (N, 2) to the nearest target (M, 2)."""
    out = np.empty(len(points))
    for a in range(0, len(points), 2048):
        d = points[a : a + 2048, None, :] - targets[None, :, :]
        out[a : a + 2048] = np.sqrt((d * d).sum(-1)).min(axis=1)
    return out

def reference_boundary(ref: np.ndarray) -> np.ndarray:
    """Pixels whose 3×3 neighbourhood holds both shadow and non-shadow in the reference:
    the one-pixel band on either side of a reference edge (tests/analytic.boundary_band, width 1)."""
    m = ref.astype(bool)
    pad = np.pad(m, 1, mode="edge")
    h, w = m.shape
    lo = np.ones_like(m)
    hi = np.zeros_like(m)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            win = pad[1 + dy : 1 + dy + h, 1 + dx : 1 + dx + w]
            lo &= win
            hi |= win
    return lo != hi


def confusion(mask: np.ndarray, ref: np.ndarray) -> dict:
    mask, ref = mask.astype(bool), ref.astype(bool)
    tp = int(np.count_nonzero(mask & ref))
    fp = int(np.count_nonzero(mask & ~ref))
    fn = int(np.count_nonzero(~mask & ref))
    tn = int(mask.size - tp - fp - fn)
    return {"tp": tp, "fp": fp, "fn": fn, "tn": tn}


def boundary_error_px(mask: np.ndarray, ref: np.ndarray) -> float:
    """Largest distance (pixels, Euclidean, centre to centre) from a wrong pixel to the nearest
    reference boundary pixel. 0 when every wrong pixel lies in the band along a reference edge
    (or nothing is wrong); inf when pixels are wrong and the reference has no edge at all."""
    wrong = mask.astype(bool) != ref.astype(bool)
    if not wrong.any():
        return 0.0
    edge = reference_boundary(ref)
    if not edge.any():
        return float("inf")
    if distance_transform_edt is not None:
        return float(distance_transform_edt(~edge)[wrong].max())
    return float(_nearest_distance(np.argwhere(wrong).astype(float), np.argwhere(edge).astype(float)).max())


def scores(c: dict) -> dict:
    """IoU, precision, recall and BER from (possibly pooled) confusion counts."""
    tp, fp, fn, tn = c["tp"], c["fp"], c["fn"], c["tn"]
    union = tp + fp + fn
    iou = 1.0 if union == 0 else tp / union
    precision = 1.0 if tp + fp == 0 else tp / (tp + fp)
    recall = 1.0 if tp + fn == 0 else tp / (tp + fn)
    tnr = 1.0 if tn + fp == 0 else tn / (tn + fp)
    ber = 1.0 - 0.5 * (recall + tnr)
    return {"iou": iou, "precision": precision, "recall": recall, "ber": ber}


def pooled(per_frame: list[dict]) -> dict:
    """Pool confusion counts over frames (micro average) and keep the worst frame's figures."""
    tot = {k: sum(c[k] for c in per_frame) for k in ("tp", "fp", "fn", "tn")}
    out = scores(tot)
    out.update(tot)
    ious = [scores(c)["iou"] for c in per_frame]
    out["min_frame_iou"] = min(ious) if ious else 1.0
    out["frames_iou_1"] = sum(1 for x in ious if x == 1.0)
    out["max_boundary_px"] = max((c.get("boundary_px", 0.0) for c in per_frame), default=0.0)
    out["wrong_px"] = tot["fp"] + tot["fn"]
    out["wrong_off_band_px"] = sum(c.get("wrong_off_band", 0) for c in per_frame)
    return out


def frame_error(mask: np.ndarray, ref: np.ndarray) -> dict:
    c = confusion(mask, ref)
    c["boundary_px"] = boundary_error_px(mask, ref)
    wrong = mask.astype(bool) != ref.astype(bool)
    c["wrong_off_band"] = int(np.count_nonzero(wrong & ~reference_boundary(ref))) if wrong.any() else 0
    return c


class Reference:
    """A reference mask with its edge band and distance-to-edge map computed once."""

    def __init__(self, ref: np.ndarray):
        self.mask = ref.astype(bool)
        self.band = reference_boundary(self.mask)
        self.has_edge = bool(self.band.any())
        self.dist = None
        if self.has_edge and distance_transform_edt is not None:
            self.dist = distance_transform_edt(~self.band).astype(np.float32)

    def error(self, mask: np.ndarray) -> dict:
        c = confusion(mask, self.mask)
        wrong = mask.astype(bool) != self.mask
        if not wrong.any():
            c["boundary_px"], c["wrong_off_band"] = 0.0, 0
        else:
            c["wrong_off_band"] = int(np.count_nonzero(wrong & ~self.band))
            if not self.has_edge:
                c["boundary_px"] = float("inf")
            elif self.dist is not None:
                c["boundary_px"] = float(self.dist[wrong].max())
            else:
                c["boundary_px"] = boundary_error_px(mask, self.mask)
        return c
