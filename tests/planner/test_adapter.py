"""LoRA adapter files: written as llama.cpp reads them, refused when broken or made for another
base model (exit 6, a message naming the file)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from conftest import run_sgdt
from sgdt.errors import ResourceError
from sgdt.planner.adapter import gguf_name, read_adapter, resolve_adapter, write_lora_gguf

ROOT = Path(__file__).resolve().parents[2]
SHA = "ab" * 32


def _pairs(rank=4, n_in=8, n_out=6, layers=2):
    rng = np.random.default_rng(0)
    return {f"base_model.model.model.layers.{i}.self_attn.q_proj":
            (rng.normal(size=(rank, n_in)), rng.normal(size=(n_out, rank))) for i in range(layers)}


def test_names_follow_llama_cpp():
    assert gguf_name("model.layers.3.self_attn.q_proj") == "blk.3.attn_q.weight"
    assert gguf_name("base_model.model.model.layers.17.mlp.down_proj") == "blk.17.ffn_down.weight"
    assert gguf_name("model.layers.0.self_attn.o_proj") == "blk.0.attn_output.weight"
    with pytest.raises(ValueError):
        gguf_name("model.layers.0.mlp.act_fn")


def test_written_adapter_reads_back(tmp_path):
    path = tmp_path / "a.gguf"
    write_lora_gguf(path, _pairs(), alpha=8.0, base_sha256=SHA)
    info = read_adapter(path)
    assert (info.rank, info.alpha, info.tensors, info.base_sha256) == (4, 8.0, 4, SHA)
    import gguf

    tensors = {t.name: t for t in gguf.GGUFReader(str(path)).tensors}
    a = tensors["blk.1.attn_q.weight.lora_a"]
    assert tuple(a.shape) == (8, 4)  # ggml order: ne = (n_in, rank), numpy (rank, n_in)
    assert np.allclose(np.asarray(a.data, dtype=np.float32),
                       _pairs()["base_model.model.model.layers.1.self_attn.q_proj"][0], atol=1e-2)
    assert not list(tmp_path.glob(".*.tmp"))  # written atomically


@pytest.mark.parametrize("damage", ["truncated", "garbage", "empty", "missing"])
def test_broken_adapters_are_refused(tmp_path, damage):
    path = tmp_path / "a.gguf"
    write_lora_gguf(path, _pairs(), alpha=8.0, base_sha256=SHA)
    data = path.read_bytes()
    if damage == "truncated":
        path.write_bytes(data[: len(data) // 3])
    elif damage == "garbage":
        path.write_bytes(bytes(np.random.default_rng(1).integers(0, 256, 4096, dtype=np.uint8)))
    elif damage == "empty":
        path.write_bytes(b"")
    else:
        path.unlink()
    with pytest.raises(ResourceError) as err:
        read_adapter(path)
    assert err.value.exit_code == 6 and str(path) in str(err.value)


def test_an_adapter_without_its_base_model_is_refused(tmp_path):
    path = tmp_path / "a.gguf"
    write_lora_gguf(path, _pairs(), alpha=8.0, base_sha256="")
    with pytest.raises(ResourceError, match="base model"):
        read_adapter(path)


def test_resolve_refuses_another_base_and_honours_none(tmp_path):
    model = tmp_path / "m.gguf"
    model.write_bytes(b"GGUF" + bytes(100))
    path = tmp_path / "a.gguf"
    write_lora_gguf(path, _pairs(), alpha=8.0, base_sha256=SHA)
    with pytest.raises(ResourceError, match="sha256"):
        resolve_adapter(str(path), model)
    assert resolve_adapter("none", model) is None
    # The shipped adapter applies only to the embedded model: another GGUF runs without it.
    assert resolve_adapter(None, model) is None
    import hashlib

    good = tmp_path / "b.gguf"
    write_lora_gguf(good, _pairs(), 8.0, hashlib.sha256(model.read_bytes()).hexdigest())
    assert resolve_adapter(str(good), model).path == good


def test_a_default_names_its_shipped_adapter_and_falls_back_to_the_first_plans(tmp_path):
    """Execution replans ask for the shipped mid-task adapter by default; an installation
    without it gets the first plan's shipped adapter, not the base model alone."""
    from sgdt.planner.adapter import DEFAULT_REPLAN_ADAPTER, default_adapter

    shipped = read_adapter(default_adapter())
    model = tmp_path / "m.gguf"  # stands for the embedded model: its sha256 is given
    sha = shipped.base_sha256
    mid = resolve_adapter(None, model, sha, default=DEFAULT_REPLAN_ADAPTER)
    assert mid.path == default_adapter(DEFAULT_REPLAN_ADAPTER) and mid.path != shipped.path
    assert resolve_adapter("default", model, sha, default="no-such-adapter").path == shipped.path
    assert resolve_adapter(None, model, sha).path == shipped.path


def test_folder_form_finds_adapter_gguf(tmp_path):
    write_lora_gguf(tmp_path / "adapter.gguf", _pairs(), 8.0, SHA)
    assert read_adapter(tmp_path).path == tmp_path / "adapter.gguf"


@pytest.mark.parametrize("kind", ["corrupt", "wrong-base"])
def test_cli_refuses_bad_adapter_with_exit_6(tmp_path, kind):
    path = tmp_path / "a.gguf"
    if kind == "corrupt":
        path.write_bytes(b"GGUF" + b"\xff" * 40)
    else:
        write_lora_gguf(path, _pairs(), alpha=8.0, base_sha256=SHA)
    proc = run_sgdt("plan", str(ROOT / "domains" / "sandwich-making.pddl"),
                    str(ROOT / "examples" / "sandwich-6.pddl"), "--planner", "llm",
                    "--adapter", str(path))
    assert proc.returncode == 6, proc.stderr
    assert str(path) in proc.stderr
    if kind == "wrong-base":
        assert "sha256" in proc.stderr and "--adapter none" in proc.stderr
