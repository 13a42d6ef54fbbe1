"""How long an evaluation's rollouts lasted, beside its fitness: eq. 2 averages over each
rollout's own length, so a robot that falls forward in a few steps scores like a fast
walker; the lengths (and the warning people see) tell which it was."""

from robomorph.shared.sim.result import describe_lengths, rollout_lengths

CONFIG = {"episode_length": 1000, "fitness_per": "rollout"}
DIVE = {"rollouts": {"lengths": [13, 14, 14, 1000]}, "config": CONFIG}
WALK = {"rollouts": {"lengths": [1000, 1000, 1000, 1000]}, "config": CONFIG}


def test_rollout_lengths_tell_a_dive_from_a_walk():
    assert rollout_lengths(DIVE) == {
        "rollouts": 4,
        "full_length": 1,
        "median_length": 14.0,
        "episode_length": 1000,
    }
    assert rollout_lengths(WALK)["full_length"] == 4
    assert rollout_lengths({"status": "failed", "rollouts": None}) is None


def test_a_dive_under_the_per_rollout_score_is_called_out():
    line, warning = describe_lengths(DIVE)
    assert line == "1 of 4 rollouts ran the whole episode (median length 14 of 1000 steps)"
    assert warning is not None and "--fitness episode" in warning
    line, warning = describe_lengths(WALK)
    assert line.startswith("4 of 4 rollouts") and warning is None
    # half of them to the end is not "most ended early"
    half = {"rollouts": {"lengths": [10, 20, 1000, 1000]}, "config": CONFIG}
    assert describe_lengths(half)[1] is None


def test_no_warning_where_the_score_already_counts_the_whole_episode():
    for per in ("episode", "survival"):
        episode = {**DIVE, "config": {**CONFIG, "fitness_per": per}}
        line, warning = describe_lengths(episode)
        assert line.startswith("1 of 4 rollouts") and warning is None
    assert describe_lengths({"status": "failed"}) == (None, None)


def test_without_the_episode_length_nothing_is_said_about_falls():
    unknown = {"rollouts": {"lengths": [12, 14, 9]}, "config": {}}
    assert rollout_lengths(unknown)["full_length"] is None
    assert describe_lengths(unknown) == ("3 rollouts (median length 12 steps)", None)
