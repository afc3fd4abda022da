"""What a record says of where it ran (mvp.machine): plain values a checkpoint can hold, the
CPU's speed and numerics flags, the commit of the code."""

from __future__ import annotations

import io
import json

import torch

from mvp import machine
from mvp.machine import SPEED_FLAGS, machine_info, machine_label


def test_machine_info_is_plain_data_that_survives_json_and_a_safe_checkpoint() -> None:
    info = machine_info(extra_fact="x")
    assert info["extra_fact"] == "x"
    assert set(info["cpu_flags"]) <= set(SPEED_FLAGS)
    assert info["torch"] == torch.__version__ and type(info["torch"]) is str
    assert info["torch_threads"] == torch.get_num_threads()
    assert json.loads(json.dumps(info)) == info
    buffer = io.BytesIO()
    torch.save({"machines": [info]}, buffer)
    buffer.seek(0)
    assert torch.load(buffer, weights_only=True)["machines"] == [info]


def test_cpu_flags_and_model_come_from_cpuinfo(tmp_path, monkeypatch) -> None:
    fake = tmp_path / "cpuinfo"
    fake.write_text(
        "processor\t: 0\nmodel name\t: Test CPU 9000\nflags\t\t: fpu sse2 avx2 fma avx512f "
        "avx512_bf16 amx_tile\n\nprocessor\t: 1\nmodel name\t: Test CPU 9000\n"
    )
    real_open = open

    def fake_open(path, *args, **kwargs):
        return real_open(fake if path == "/proc/cpuinfo" else path, *args, **kwargs)

    machine._cpuinfo.cache_clear()
    monkeypatch.setattr("builtins.open", fake_open)
    try:
        info = machine_info()
        assert info["cpu"] == "Test CPU 9000"
        assert info["cpu_flags"] == ["avx2", "fma", "avx512f", "avx512_bf16", "amx_tile"]
    finally:
        monkeypatch.undo()
        machine._cpuinfo.cache_clear()
    assert machine_label(info) == "Test CPU 9000 (bf16)"
    assert machine_label(info | {"cpu_flags": ["avx2"]}) == "Test CPU 9000"
    assert machine_label(info | {"gpu": "NVIDIA H100"}) == "NVIDIA H100"
    assert machine_label(None) == "unknown"


def test_the_commit_is_this_checkout_s_and_says_when_it_was_changed() -> None:
    commit = machine.code_commit()
    if commit is not None:  # (an installed wheel has none)
        head = commit.removesuffix("+dirty")
        assert len(head) == 40 and all(c in "0123456789abcdef" for c in head)
