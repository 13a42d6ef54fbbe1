"""The tasks a transaction returns and the timers it applies."""

import dataclasses

import pytest

from robomorph.shared.coordination.outbox import EvaluateTask, GenerateTask, Timers, VideoTask
from robomorph.shared.settings import Settings


def test_timers_come_from_the_settings_the_operator_set():
    settings = Settings(
        ROBOMORPH_LEASE_S=31, ROBOMORPH_DISPATCH_TIMEOUT_S=62,
        ROBOMORPH_GENERATE_LIMIT_S=93, ROBOMORPH_WORKER_OFFLINE_S=44,
        ROBOMORPH_PROPOSALS_IN_FLIGHT_MAX=5,
    )  # fmt: skip
    assert Timers.from_settings(settings) == Timers(
        lease_s=31, dispatch_timeout_s=62, generate_timeout_s=93, worker_offline_s=44,
        proposals_in_flight_max=5,
    )  # fmt: skip


def test_the_default_timers_match_the_settings_defaults():
    fields = Settings.model_fields
    assert Timers() == Timers(
        lease_s=fields["lease_s"].default,
        dispatch_timeout_s=fields["dispatch_timeout_s"].default,
        generate_timeout_s=fields["generate_time_limit_s"].default,
        worker_offline_s=fields["worker_offline_s"].default,
        proposals_in_flight_max=fields["proposals_in_flight_max"].default,
    )


def test_tasks_are_values_that_carry_ids_not_rows():
    task = EvaluateTask(evaluation=3, attempt=2, queue="gpu.w1", worker="w1")
    assert task == EvaluateTask(3, 2, "gpu.w1", "w1") and hash(task) == hash(
        EvaluateTask(3, 2, "gpu.w1", "w1")
    )
    for value in (task, GenerateTask(1, 1), VideoTask(7)):
        with pytest.raises(dataclasses.FrozenInstanceError):
            value.attempt = 9  # type: ignore[misc]


def test_the_operators_cap_on_proposals_in_flight_is_bounded_and_named():
    from pydantic import ValidationError

    with pytest.raises(ValidationError) as caught:
        Settings(ROBOMORPH_PROPOSALS_IN_FLIGHT_MAX=0)
    assert "ROBOMORPH_PROPOSALS_IN_FLIGHT_MAX" in str(caught.value)
