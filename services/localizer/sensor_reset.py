"""Sensor resetting: pose hypotheses computed from one vision frame alone (Lenser & Veloso 2000).

When the filter is lost or has just been kidnapped, its particles are far
from the truth and no amount of reweighting brings them back. The current
frame itself constrains the pose; this module turns it into candidate poses:

* two landmarks (flags, goal posts) with body-frame ground points ``b_i, b_j``
  and field points ``L_i, L_j`` fix the pose:
  ``theta = atan2(L_j - L_i) - atan2(b_j - b_i)``, ``t = L - Rz(theta) b``;
* one landmark fixes the pose up to the heading: ``t = L - Rz(theta) b`` for
  every candidate heading;
* a straight painted line seen in the body frame at angle ``phi`` gives the
  heading up to the four axis directions of the field's straight lines
  (``theta = k pi/2 - phi``); with the heading known, a line parallel to the
  field's x axis gives ``t_y`` (one candidate per such field line) and one
  parallel to y gives ``t_x``; a coordinate no line fixes is sampled along
  the field.

Candidates are scored with the frame's likelihood (the particle filter's
own), and the best ones returned: ambiguous views (the field's mirror
symmetry with lines only) return all the equally good candidates, so the
filter stays multi-modal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shared.field import FieldModel
from services.localizer.observation import FrameLikelihood, FrameObservations

__all__ = ["ResetSettings", "pose_hypotheses", "poses_from_landmark_pairs", "headings_from_lines"]


@dataclass(frozen=True)
class ResetSettings:
    """Hypothesis generation: minimum lengths (m), angle tolerance (rad), sampling steps, how many to keep."""

    min_pair_separation: float = 0.5
    min_line_length: float = 0.5
    axis_tolerance: float = math.radians(6.0)
    heading_step: float = math.radians(1.0)
    free_axis_step: float = 0.25
    keep_log_likelihood: float = 6.0
    shortlist_log_likelihood: float = 16.0
    distinct_xy: float = 0.03
    distinct_theta: float = math.radians(0.3)
    shortlist: int = 150
    max_hypotheses: int = 400


def _rotate(xy: np.ndarray, theta: np.ndarray | float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.stack((c * xy[..., 0] - s * xy[..., 1], s * xy[..., 0] + c * xy[..., 1]), axis=-1)


def poses_from_landmark_pairs(frame: FrameObservations, min_separation: float) -> np.ndarray:
    """Poses (M, 3) from every pair of seen landmarks at least ``min_separation`` m apart on the field."""
    k = frame.n_landmarks
    if k < 2:
        return np.empty((0, 3))
    i, j = np.triu_indices(k, 1)
    lf = frame.landmark_field[:, :2]
    lb = frame.landmark_body[:, :2]
    dl = lf[j] - lf[i]
    db = lb[j] - lb[i]
    ok = np.hypot(dl[:, 0], dl[:, 1]) >= min_separation
    i, j, dl, db = i[ok], j[ok], dl[ok], db[ok]
    theta = np.arctan2(dl[:, 1], dl[:, 0]) - np.arctan2(db[:, 1], db[:, 0])
    t = 0.5 * ((lf[i] - _rotate(lb[i], theta)) + (lf[j] - _rotate(lb[j], theta)))
    return np.column_stack((t, (theta + np.pi) % (2 * np.pi) - np.pi))


def _seen_segments(frame: FrameObservations, min_length: float) -> tuple[np.ndarray, np.ndarray]:
    """Body-frame ground ends (L, 2, 2) and directions (L,) of the seen lines at least ``min_length`` long."""
    ends = frame.line_body[:, :2].reshape(-1, 2, 2)
    d = ends[:, 1] - ends[:, 0]
    keep = np.hypot(d[:, 0], d[:, 1]) >= min_length
    return ends[keep], np.arctan2(d[keep, 1], d[keep, 0])


def headings_from_lines(frame: FrameObservations, min_length: float) -> np.ndarray:
    """Candidate headings (H,): each long seen line aligned with each of the four field axes."""
    _, phi = _seen_segments(frame, min_length)
    if len(phi) == 0:
        return np.empty(0)
    theta = (np.arange(4)[None, :] * (np.pi / 2) - phi[:, None]).ravel()
    theta = (theta + np.pi) % (2 * np.pi) - np.pi
    # merge candidates within 2 degrees (parallel seen lines give the same ones)
    theta = np.sort(theta)
    keep = np.concatenate(([True], np.diff(theta) > math.radians(2.0)))
    return theta[keep]


def _axis_lines(field_team: FieldModel, tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """The field's straight lines: y of those along x, x of those along y (unique values)."""
    seg = field_team.lines_array
    d = seg[:, 2:] - seg[:, :2]
    ang = np.abs(np.arctan2(d[:, 1], d[:, 0])) % np.pi
    along_x = (ang < tolerance) | (ang > np.pi - tolerance)
    along_y = np.abs(ang - np.pi / 2) < tolerance
    long_enough = np.hypot(d[:, 0], d[:, 1]) > 1.5  # not a centre-circle chord
    return np.unique(seg[along_x & long_enough, 1]), np.unique(seg[along_y & long_enough, 0])


def _positions_from_lines(
    frame: FrameObservations, field_team: FieldModel, theta: float, settings: ResetSettings
) -> np.ndarray:
    """Candidate positions (M, 2) for heading ``theta`` from the seen lines alone."""
    ends, phi = _seen_segments(frame, settings.min_line_length)
    if len(ends) == 0:
        return np.empty((0, 2))
    rotated = _rotate(ends, theta)  # seen lines in field axes, relative to the body origin
    field_dir = (phi + theta) % np.pi
    tol = settings.axis_tolerance
    along_x = (field_dir < tol) | (field_dir > np.pi - tol)
    along_y = np.abs(field_dir - np.pi / 2) < tol
    ys_field, xs_field = _axis_lines(field_team, tol)
    tx = (xs_field[None, :] - rotated[along_y, :, 0].mean(axis=1)[:, None]).ravel()
    ty = (ys_field[None, :] - rotated[along_x, :, 1].mean(axis=1)[:, None]).ravel()
    # the field, its border (the referee stands robots up at its outer edge) and 1 m beyond
    hl = field_team.half_length + field_team.margin + 1.0
    hw = field_team.half_width + field_team.margin + 1.0
    tx = tx[np.abs(tx) <= hl]
    ty = ty[np.abs(ty) <= hw]
    if len(tx) == 0 and len(ty) == 0:
        return np.empty((0, 2))
    if len(tx) == 0:
        tx = np.arange(-hl, hl + 1e-9, settings.free_axis_step)
    if len(ty) == 0:
        ty = np.arange(-hw, hw + 1e-9, settings.free_axis_step)
    gx, gy = np.meshgrid(tx, ty)
    return np.column_stack((gx.ravel(), gy.ravel()))


def _distinct(poses: np.ndarray, radius_xy: float, radius_theta: float, limit: int) -> np.ndarray:
    """Indexes of the first of each group of near-identical poses (M, 3), in order, at most ``limit``.

    Poses are binned on a grid of the given radii: one per occupied cell, so
    two poses closer than a cell may both survive; that only costs time.
    """
    keys = np.column_stack(
        (
            np.floor(poses[:, 0] / radius_xy),
            np.floor(poses[:, 1] / radius_xy),
            np.floor((poses[:, 2] + np.pi) / radius_theta),
        )
    ).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return np.sort(first)[:limit]


def pose_hypotheses(
    likelihood: FrameLikelihood, settings: ResetSettings = ResetSettings()
) -> tuple[np.ndarray, np.ndarray]:
    """The frame's best pose hypotheses (M, 3) and their log-likelihoods (M,), best first.

    ``likelihood`` is the frame compiled for scoring (its camera height
    offset is the one assumed). Candidates are scored with it (seen landmarks and
    lines, landmarks missing from view); the best ``shortlist`` are scored
    again with the painted lines expected in view but not seen. Keeps those
    within ``keep_log_likelihood`` of the best, at most ``max_hypotheses``.
    Empty arrays when the frame constrains nothing (no landmark, no long line).
    """
    frame = likelihood.frame
    field_team = likelihood.geometry.field
    candidates = [poses_from_landmark_pairs(frame, settings.min_pair_separation)]
    headings = headings_from_lines(frame, settings.min_line_length)
    if frame.n_landmarks >= 1:
        if len(headings) == 0 or frame.n_landmarks == 1:
            # one landmark: the pose lies on a circle around it, heading free
            all_headings = np.arange(-np.pi, np.pi, settings.heading_step)
            headings = np.concatenate((headings, all_headings)) if len(headings) else all_headings
        lf = frame.landmark_field[:, :2]
        lb = frame.landmark_body[:, :2]
        for k in range(frame.n_landmarks):
            t = lf[k] - _rotate(np.broadcast_to(lb[k], (len(headings), 2)), headings)
            candidates.append(np.column_stack((t, headings)))
    else:
        for theta in headings:
            xy = _positions_from_lines(frame, field_team, float(theta), settings)
            if len(xy):
                candidates.append(np.column_stack((xy, np.full(len(xy), theta))))
    poses = np.concatenate(candidates)
    if len(poses) == 0:
        return poses, np.empty(0)
    ll = likelihood(poses, explained=False).log_likelihood
    order = np.argsort(-ll)
    # the shortlist: near-best candidates, near-duplicates removed (the negative test is costly)
    order = order[ll[order] >= ll[order[0]] - settings.shortlist_log_likelihood]
    poses = poses[order]
    poses = poses[_distinct(poses, settings.distinct_xy, settings.distinct_theta, settings.shortlist)]
    ll = likelihood(poses, explained=False, negative_lines=True).log_likelihood
    order = np.argsort(-ll)
    keep = order[ll[order] >= ll[order[0]] - settings.keep_log_likelihood][: settings.max_hypotheses]
    return poses[keep], ll[keep]
