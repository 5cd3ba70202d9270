"""``train.bf16=auto`` on a CPU by measurement (issue 26): the decision from fake capabilities and fake
measurements (never from a timing), the CPU text parser, the measurement file and its errors, ``crt bench``'s
summary of the training rows, and what "auto" resolves to on this machine."""
import json

import pytest
import torch

from crt_core.bench.bf16_choice import bf16_choice, format_bf16_choice
from crt_core.errors import UserError
from crt_core.training import precision
from crt_core.training.bf16_auto import (MIN_GAIN, Bf16Measurement, decide_cpu_bf16, load_measurement,
                                         measurement_file, record_measurement)
from crt_core.training.cpu_capability import CpuCapability, parse_cpu_text, read_cpu_capability

AMX = CpuCapability("Intel Xeon Platinum 8480+", ("avx2", "avx512f", "avx512_bf16", "amx_tile", "amx_bf16"),
                    "AVX512")
AVX2 = CpuCapability("AMD EPYC", ("avx2",), "AVX2")


def measured(model: str, speedup: float) -> Bf16Measurement:
    return Bf16Measurement(cpu_model=model, speedup=speedup, fp32_ms=100.0, bf16_ms=100.0 / speedup,
                           step="one Adam step", torch="2.13.0", threads=2, measured_at="2026-12-18T00:00:00+00:00")


@pytest.fixture(autouse=True)
def private_measurements(tmp_path, monkeypatch):
    """Every test here reads and writes its own measurement file, never the user's cache."""
    monkeypatch.setenv("CRT_BF16_FILE", str(tmp_path / "bf16_cpu.json"))
    return tmp_path / "bf16_cpu.json"


def test_amx_with_a_measured_gain_is_on():
    use, why = decide_cpu_bf16(AMX, measured(AMX.model, 1.5))
    assert use is True and "1.50×" in why and "bf16" in why


def test_avx2_without_a_measurement_is_off_and_says_so():
    use, why = decide_cpu_bf16(AVX2, None)
    assert use is False and why.startswith("fp32") and "no measurement" in why and "crt bench" in why


def test_a_measured_loss_is_off_even_with_amx():
    assert decide_cpu_bf16(AMX, measured(AMX.model, 0.42))[0] is False
    assert decide_cpu_bf16(AVX2, measured(AVX2.model, 0.42)) == (
        False, "fp32: crt bench measured bf16 at 0.42× the fp32 speed on AMD EPYC (2026-12-18T00:00:00+00:00; "
               f"on from {MIN_GAIN:.2f}×)")


def test_gain_within_noise_is_off_and_unmeasured_amx_is_on():
    assert decide_cpu_bf16(AMX, measured(AMX.model, 1.02))[0] is False
    assert decide_cpu_bf16(AVX2, measured(AVX2.model, 1.3))[0] is True     # the measurement decides, not flags
    use, why = decide_cpu_bf16(AMX, None)
    assert use is True and "AMX-BF16" in why and "not measured" in why
    tile_only = CpuCapability("x", ("avx512f", "amx_tile"), "AVX512")      # AMX tiles without bf16
    assert decide_cpu_bf16(tile_only, None)[0] is False


def test_cpu_text_of_cpuinfo_and_lscpu():
    cpuinfo = "processor\t: 0\nmodel name\t: AMD EPYC\nflags\t\t: fpu sse avx avx2 fma\n\nprocessor\t: 1\n"
    assert parse_cpu_text(cpuinfo) == ("AMD EPYC", {"fpu", "sse", "avx", "avx2", "fma"})
    lscpu = "Architecture:  x86_64\nModel name:    Intel(R) Xeon(R) Platinum 8480+\nFlags:  avx2 amx_bf16 amx_tile\n"
    assert parse_cpu_text(lscpu) == ("Intel(R) Xeon(R) Platinum 8480+", {"avx2", "amx_bf16", "amx_tile"})
    assert parse_cpu_text("") == (None, set())
    assert AVX2.describe() == "AMD EPYC: avx2 (no avx512f, avx512_bf16, amx_tile, amx_bf16), torch AVX2"


def test_measurements_round_trip_per_cpu_model(private_measurements):
    assert measurement_file() == private_measurements
    assert load_measurement(AVX2.model) is None
    record_measurement(measured(AVX2.model, 0.42))
    record_measurement(measured(AMX.model, 1.5))
    assert load_measurement(AVX2.model) == measured(AVX2.model, 0.42)
    assert load_measurement(AMX.model).speedup == 1.5
    record_measurement(measured(AVX2.model, 0.5))                       # a new bench replaces that model's entry
    assert load_measurement(AVX2.model).speedup == 0.5 and load_measurement(AMX.model).speedup == 1.5


def test_a_malformed_measurement_file_names_the_file_and_field(private_measurements):
    private_measurements.write_text("{not json")
    with pytest.raises(UserError, match=r"bf16_cpu.json: line 1: not valid JSON"):
        load_measurement("AMD EPYC")
    private_measurements.write_text(json.dumps({"cpus": {"AMD EPYC": {"speedup": "fast", "fp32_ms": 1,
                                                                      "bf16_ms": 1}}}))
    with pytest.raises(UserError, match=r"bf16_cpu.json: field 'cpus.AMD EPYC.speedup' is 'fast', not a positive"):
        load_measurement("AMD EPYC")
    private_measurements.write_text(json.dumps({"format": 1}))
    with pytest.raises(UserError, match=r"bf16_cpu.json: field 'cpus' is missing"):
        load_measurement("AMD EPYC")


def _throughput(speedups):
    return {"bf16_native": False, "bf16_support": "fake",
            "default": {m: {"fp32_ms_per_step": 100.0, "bf16_ms_per_step": 100.0 / s, "bf16_speedup": s}
                        for m, s in speedups.items()}}


def test_bench_summarises_the_default_rows_decides_and_records(private_measurements):
    d = bf16_choice(_throughput({"crt": 0.5, "aben": 0.32}), cap=AVX2, record=True)
    assert d["bf16_speedup"] == pytest.approx(0.4) and d["auto_uses_bf16"] is False     # geometric mean
    assert d["recorded_in"] == str(private_measurements)
    assert load_measurement(AVX2.model).speedup == pytest.approx(0.4)
    text = "\n".join(format_bf16_choice(d))
    assert "AMD EPYC: avx2" in text and "bf16 0.40× fp32" in text and "train.bf16=auto here: fp32" in text
    gain = bf16_choice(_throughput({"crt": 1.4, "aben": 1.6}), cap=AMX)
    assert gain["auto_uses_bf16"] is True and gain["recorded_in"] is None
    with pytest.raises(ValueError, match="no 'default' rows"):
        bf16_choice({"paper": {}}, cap=AVX2)


def test_auto_follows_the_measurement_of_this_cpu_model(monkeypatch):
    monkeypatch.setattr(precision, "read_cpu_capability", lambda: AMX)
    assert precision.resolve_bf16("auto", torch.device("cpu"))[0] is True           # AMX, not measured
    record_measurement(measured(AMX.model, 0.9))
    use, note = precision.resolve_bf16("auto", torch.device("cpu"))
    assert use is False and "0.90×" in note
    assert precision.resolve_bf16(True, torch.device("cpu"))[0] is True             # forced stays forced


def test_auto_is_off_on_this_machine_when_it_has_no_amx():
    cap = read_cpu_capability()
    if cap.amx:
        pytest.skip(f"this machine has AMX-BF16 ({cap.describe()})")
    use, note = precision.resolve_bf16("auto", torch.device("cpu"))
    assert use is False and note.startswith("fp32")


def test_crt_bench_records_unless_told_not_to(monkeypatch, capsys):
    from crt_core.cli import commands

    calls = []
    monkeypatch.setattr(commands, "run_benchmarks", lambda **kw: calls.append(kw) or {"stub": True})
    monkeypatch.setattr(commands, "format_benchmarks", lambda d: "report")
    assert commands.main(["bench", "--quick"]) == 0 and commands.main(["bench", "--no-record"]) == 0
    assert [c["record_bf16"] for c in calls] == [True, False]
    assert capsys.readouterr().out == "report\nreport\n"
