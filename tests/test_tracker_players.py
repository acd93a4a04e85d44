"""Player tracks: constant velocity per (team, unum), reports with age, timeout to lost."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.tracker.ball import TrackerInputError
from services.tracker.players import PlayerTrackerParams, PlayerTracks, player_ground_position

R = np.eye(2) * 0.03**2
OPP = ("Opp", 4)
MATE = ("Apollo3D", 7)


def walk(tracks: PlayerTracks, key, start, velocity, cycles: int, rng, sd: float = 0.03) -> np.ndarray:
    """A robot walking straight, seen every 3rd cycle with noise ``sd`` (m); returns its true final position."""
    p = np.array(start, dtype=float)
    v = np.array(velocity, dtype=float)
    for k in range(cycles):
        if k:
            tracks.predict(1)
            p = p + 0.02 * v
        if k % 3 == 0:
            tracks.update_vision([key], (p + rng.normal(0.0, sd, 2))[None], (np.eye(2) * sd**2)[None])
    return p


def test_walking_player_gets_its_velocity():
    rng = np.random.default_rng(2)
    tracks = PlayerTracks()
    truth = walk(tracks, OPP, (3.0, -2.0), (0.6, 0.2), 150, rng)
    x, p = tracks.state(*OPP)
    assert np.hypot(*(x[:2] - truth)) < 0.05
    assert np.hypot(*(x[2:] - [0.6, 0.2])) < 0.1
    assert tracks.counters["tracks_created"] == 1
    assert tracks.counters["gate_events"] == 0


def test_tracks_are_predicted_together_and_kept_apart():
    rng = np.random.default_rng(4)
    tracks = PlayerTracks()
    for k in range(90):
        if k:
            tracks.predict(1)
        if k % 3 == 0:
            keys = [OPP, MATE, ("Opp", 5)]
            z = np.array([[1.0, 1.0], [-2.0, 3.0], [5.0, -4.0]]) + rng.normal(0, 0.03, (3, 2))
            tracks.update_vision(keys, z, np.repeat(R[None], 3, axis=0))
    assert len(tracks) == 3
    assert tracks.state(*MATE)[0][:2] == pytest.approx([-2.0, 3.0], abs=0.03)
    est = {(e.team, e.unum): e for e in tracks.estimates("Apollo3D")}
    assert est[MATE].teammate and not est[OPP].teammate
    assert len(est[OPP].cov) == 16


def test_unseen_track_grows_then_is_lost_not_deleted():
    params = PlayerTrackerParams(lost_timeout_s=3.0)
    tracks = PlayerTracks(params)
    walk(tracks, OPP, (0.0, 0.0), (0.5, 0.0), 60, np.random.default_rng(0))
    variances = []
    for _ in range(160):  # 3.2 s unseen
        tracks.predict(1)
        variances.append(tracks.state(*OPP)[1][0, 0])
        if tracks.age_s(*OPP) <= 3.0:
            assert not tracks.is_lost(*OPP)
    assert np.all(np.diff(variances) > 0)
    assert tracks.is_lost(*OPP)
    (e,) = tracks.estimates("Apollo3D")
    assert e.lost and e.age_s > 3.0
    assert (e.vx, e.vy) == (0.0, 0.0)  # a lost track holds its position
    held = e.x
    tracks.predict(50)
    assert tracks.estimates("Apollo3D")[0].x == held
    # Seen again: revived.
    tracks.update_vision([OPP], np.array([[2.5, 0.0]]), R[None])
    (e,) = tracks.estimates("Apollo3D")
    assert not e.lost and e.age_s == 0.0 and e.x == pytest.approx(2.5, abs=0.01)


def test_a_jump_restarts_the_track():
    tracks = PlayerTracks()
    walk(tracks, OPP, (0.0, 0.0), (0.0, 0.0), 30, np.random.default_rng(1))
    tracks.predict(1)
    tracks.update_vision([OPP], np.array([[-8.0, 4.0]]), R[None])  # beamed elsewhere
    assert tracks.counters["gate_events"] == 1
    assert tracks.state(*OPP)[0] == pytest.approx([-8.0, 4.0, 0.0, 0.0])


def test_report_with_age_is_retrodicted():
    # A well-known walk (1 mm vision noise); the teammate says where it was 0.4 s ago.
    def track() -> tuple[PlayerTracks, np.ndarray]:
        tracks = PlayerTracks(PlayerTrackerParams(accel_noise_sd_mps2=0.1))
        truth = walk(tracks, MATE, (0.0, 0.0), (0.6, 0.0), 150, np.random.default_rng(6), sd=0.001)
        return tracks, truth

    tracks, truth = track()
    before = tracks.state(*MATE)[0]
    assert tracks.update_from_report(*MATE, x=truth[0] - 0.24, y=truth[1], age_s=0.4, sd_m=0.01)
    assert tracks.state(*MATE)[0][:2] == pytest.approx(before[:2], abs=0.005)  # consistent: little change
    assert tracks.counters["reports_fused"] == 1
    # The same position taken as current is 0.24 m behind: implausible.
    tracks, truth = track()
    assert not tracks.update_from_report(*MATE, x=truth[0] - 0.24, y=truth[1], age_s=0.0, sd_m=0.01)
    assert tracks.counters["reports_gated"] == 1


def test_report_of_an_unknown_teammate_starts_a_track():
    tracks = PlayerTracks()
    assert tracks.update_from_report(*MATE, x=1.0, y=2.0, age_s=0.1, sd_m=0.1)
    assert MATE in tracks


def test_stale_report_is_dropped_and_counted():
    tracks = PlayerTracks()
    assert not tracks.update_from_report(*MATE, x=1.0, y=2.0, age_s=1.5, sd_m=0.1)
    assert tracks.counters["reports_stale"] == 1 and MATE not in tracks


def test_implausible_report_is_gated_while_seen():
    tracks = PlayerTracks()
    walk(tracks, MATE, (0.0, 0.0), (0.0, 0.0), 30, np.random.default_rng(3))
    assert not tracks.update_from_report(*MATE, x=6.0, y=0.0, age_s=0.1, sd_m=0.05)
    assert tracks.counters["reports_gated"] == 1


@pytest.mark.parametrize(
    "kwargs",
    [dict(age_s=-0.1, sd_m=0.1), dict(age_s=0.1, sd_m=-1.0), dict(age_s=math.inf, sd_m=0.1)],
)
def test_bad_report_raises(kwargs):
    with pytest.raises(TrackerInputError):
        PlayerTracks().update_from_report(*MATE, x=0.0, y=0.0, **kwargs)


def test_same_player_twice_in_one_frame_raises():
    with pytest.raises(TrackerInputError, match="twice"):
        PlayerTracks().update_vision([OPP, OPP], np.zeros((2, 2)), np.repeat(R[None], 2, axis=0))


def test_ground_position_prefers_the_feet_then_the_head():
    params = PlayerTrackerParams()
    c = np.eye(2) * 1e-4
    parts = {
        "head": (np.array([1.0, 1.0]), c),
        "lfoot": (np.array([1.1, 0.9]), c),
        "rfoot": (np.array([0.9, 1.1]), c),
        "llowerarm": (np.array([5.0, 5.0]), c),
    }
    xy, cov = player_ground_position(parts, params)
    assert xy == pytest.approx([1.0, 1.0])
    assert cov[0, 0] == pytest.approx(1e-4 / 2 + params.feet_offset_sd_m**2)
    del parts["lfoot"]
    xy, cov = player_ground_position(parts, params)
    assert xy == pytest.approx([1.0, 1.0]) and cov[0, 0] == pytest.approx(1e-4 + params.head_offset_sd_m**2)
    xy, _ = player_ground_position({"llowerarm": parts["llowerarm"]}, params)
    assert xy == pytest.approx([5.0, 5.0])
    assert player_ground_position({"tail": parts["head"]}, params) is None
