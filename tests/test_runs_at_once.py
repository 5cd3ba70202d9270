"""crt_core.bench.runs_at_once: k training processes at once, timed together (structure and arithmetic only;
never a timing assertion)."""
import pytest

from crt_core.bench import runs_at_once
from crt_core.bench.runs_at_once import bench_runs_at_once, format_runs_at_once, step_time_at_once


def test_two_processes_at_once_report_a_positive_step_time():
    t = step_time_at_once(2, profile_name="smoke", repeats=1, warmup=0)
    assert 0 < t < 600


def test_the_rows_are_ratios_to_one_process(monkeypatch):
    times = {1: 0.10, 2: 0.15, 3: 0.30}
    monkeypatch.setattr(runs_at_once, "step_time_at_once", lambda k, *a, **kw: times[k])
    d = bench_runs_at_once(max_processes=3, profile_name="smoke")
    assert [r["processes"] for r in d["rows"]] == [1, 2, 3]
    assert [round(r["slowdown"], 6) for r in d["rows"]] == [1.0, 1.5, 3.0]
    assert [round(r["throughput_gain"], 6) for r in d["rows"]] == [1.0, round(2 / 1.5, 6), 1.0]
    text = "\n".join(format_runs_at_once(d))
    assert "k=2: 150.0 ms a step (1.50× alone) → 1.33× one run's throughput" in text


@pytest.mark.parametrize("bad", [0, -1])
def test_no_processes_is_an_error(bad):
    with pytest.raises(ValueError, match="must be >= 1"):
        bench_runs_at_once(max_processes=bad)
    with pytest.raises(ValueError, match="must be >= 1"):
        step_time_at_once(bad)


def test_a_benchmark_process_that_fails_is_reported_at_once():
    """An unknown profile makes every spawned process fail before it times anything: a RuntimeError naming the
    exit codes, not a wait for the timeout."""
    with pytest.raises(RuntimeError, match="0 of 2 benchmark processes reported a time \\(exit codes"):
        step_time_at_once(2, profile_name="no-such-profile", repeats=1, warmup=0, timeout_s=120)
