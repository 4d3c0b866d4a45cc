"""The viewer's pure parts: frame playback at the sim's rate with a bounded lag, and the trail."""

from __future__ import annotations

from app.viewer import FramePlayer, Trail


def test_frame_player_plays_at_the_sim_rate_and_bounds_the_lag():
    player = FramePlayer(frame_hz=42.0, max_backlog=12)
    poses = [(float(i), 0.0, 0.0, 1.0, 0.0, 0.0, 0.0) for i in range(4)]
    assert player.push(poses) == []
    shown = [p[0] for t in range(3) for p in player.advance(1 / 30)]  # 1.4 poses per tick
    assert shown == [0.0, 1.0, 2.0, 3.0][: len(shown)] and len(shown) == 4
    assert player.advance(1 / 30) == []  # waiting: hold the last pose
    player.push([(float(i), 0, 0, 1, 0, 0, 0) for i in range(40)])  # a sim running ahead
    player.advance(1 / 30)
    assert len(player) == 12 and player.skipped == 40 - 1 - 12
    assert player.push(poses, reset=True) == poses[:1] and len(player) == 3


def test_trail_keeps_spaced_points_up_to_its_cap():
    trail = Trail(cap=5, spacing=0.05)
    for i in range(10):
        trail.add(0.02 * i, 0.0, 1.0)  # 2 cm steps: every third point kept
    assert len(trail) == 4
    for i in range(10):
        trail.add(1.0 + i, 0.0, 1.0)
    assert len(trail) == 5 and trail.segments().shape == (4, 2, 3)
    trail.clear()
    assert len(trail) == 0 and trail.segments().shape == (0, 2, 3)
