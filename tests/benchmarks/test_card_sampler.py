"""benchmarks.host.CardSampler: the cards' utilisation during a measurement, from
`nvidia-smi -l` (a stand-in script here, where no card is), and the busy share after the
first samples."""

import os
import stat
import time

from benchmarks.host import CardSampler

# what `nvidia-smi --query-gpu=index,utilization.gpu,memory.used ... -l N` prints: a line
# per card per interval; this one prints a fixed sequence fast, then waits to be stopped
STAND_IN = """#!/bin/sh
for u in 0 5 90 95 100 40; do
  echo "0, $u, 1000"
  echo "1, 0, 10"
done
echo "0, 9"
sleep 30
"""


def test_samples_are_read_per_card_and_the_first_ones_skipped(tmp_path, monkeypatch):
    script = tmp_path / "nvidia-smi"
    script.write_text(STAND_IN)
    script.chmod(script.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setenv("PATH", f"{tmp_path}{os.pathsep}{os.environ['PATH']}")
    with CardSampler(interval=5) as cards:
        time.sleep(0.5)
    summary = cards.summary(skip_s=10)  # the first two samples (0 and 5 %) skipped
    zero, one = summary["cards"]["0"], summary["cards"]["1"]
    assert zero["utilization_pct"] == [0, 5, 90, 95, 100, 40]  # the cut-short line dropped
    assert zero["memory_mib"] == [1000] * 6
    assert zero["mean_pct_after_skip"] == 81.2  # (90 + 95 + 100 + 40) / 4
    assert zero["share_busy_after_skip"] == 0.75  # 3 of 4 at or above 85 %
    assert one["share_busy_after_skip"] == 0.0


def test_without_nvidia_smi_nothing_is_recorded(tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path))
    with CardSampler() as cards:
        pass
    assert cards.summary() is None
