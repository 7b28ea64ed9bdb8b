"""LoRA adapters for the planner's LLM, as GGUF files that llama.cpp applies at load time.

An sgdt adapter is a GGUF of ``general.type = adapter``, ``adapter.type = lora`` with
``adapter.lora.alpha``, holding ``blk.N.<tensor>.weight.lora_a`` (numpy shape (rank, n_in)) and
``.lora_b`` ((n_out, rank)) for the attention and MLP projections. It also records the sha256 of
the base GGUF it was trained on (``sgdt.base_sha256``): llama.cpp would apply an adapter to any
model of the same architecture and shape, silently producing nonsense, so sgdt refuses a base
whose sha256 differs.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass
from pathlib import Path


from sgdt.data import data_dir
from sgdt.errors import InputError, ResourceError
from sgdt.io import sha256_file, temp_beside

DEFAULT_ADAPTER = "planner-lora"  # checkpoints/planner-lora/adapter.gguf
# execution replans from perceived mid-task states: checkpoints/planner-lora-midtask/adapter.gguf
DEFAULT_REPLAN_ADAPTER = "planner-lora-midtask"
ADAPTER_FILE = "adapter.gguf"
# Hugging Face module name -> llama.cpp tensor name, per layer.
HF_TO_GGUF = {
    "self_attn.q_proj": "attn_q", "self_attn.k_proj": "attn_k", "self_attn.v_proj": "attn_v",
    "self_attn.o_proj": "attn_output", "mlp.gate_proj": "ffn_gate", "mlp.up_proj": "ffn_up",
    "mlp.down_proj": "ffn_down",
}
TARGET_MODULES = sorted({k.split(".")[1] for k in HF_TO_GGUF})


@dataclass(frozen=True)
class AdapterInfo:
    path: Path
    base_sha256: str
    rank: int
    alpha: float
    tensors: int
    name: str


def gguf_name(hf_module: str) -> str:
    """``...layers.3.self_attn.q_proj`` -> ``blk.3.attn_q.weight``."""
    m = re.search(r"layers\.(\d+)\.((?:self_attn|mlp)\.\w+_proj)$", hf_module)
    if not m or m.group(2) not in HF_TO_GGUF:
        raise ValueError(f"no llama.cpp tensor for module {hf_module!r}")
    return f"blk.{m.group(1)}.{HF_TO_GGUF[m.group(2)]}.weight"


def write_lora_gguf(path: Path, pairs: dict[str, tuple], alpha: float, base_sha256: str,
                    architecture: str = "gemma3", name: str = "sgdt planner LoRA") -> None:
    """Write ``{hf_module: (A (rank, n_in), B (n_out, rank))}`` as a llama.cpp LoRA GGUF,
    atomically."""
    import gguf
    import numpy as np  # here, not at the top: the backend imports this module at its start

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_beside(path)
    writer = gguf.GGUFWriter(str(tmp), architecture)
    writer.add_string("general.type", "adapter")
    writer.add_string("general.name", name)
    writer.add_string("adapter.type", "lora")
    writer.add_float32("adapter.lora.alpha", float(alpha))
    writer.add_string("sgdt.base_sha256", base_sha256)
    for module in sorted(pairs):
        a, b = pairs[module]
        base = gguf_name(module)
        # float16 halves the file; llama.cpp computes the LoRA product in float32 either way.
        writer.add_tensor(f"{base}.lora_a", np.ascontiguousarray(a, dtype=np.float16))
        writer.add_tensor(f"{base}.lora_b", np.ascontiguousarray(b, dtype=np.float16))
    try:
        writer.write_header_to_file()
        writer.write_kv_data_to_file()
        writer.write_tensors_to_file()
        writer.close()
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def read_adapter(path: str | os.PathLike) -> AdapterInfo:
    """Check that ``path`` is a readable sgdt LoRA GGUF; ResourceError (exit 6) if not."""
    path = Path(path).expanduser()
    if path.is_dir():
        path = path / ADAPTER_FILE
    if not path.is_file():
        raise ResourceError("adapter file not found", source=str(path))
    try:
        import gguf

        reader = gguf.GGUFReader(str(path))
    except Exception as exc:  # truncated, wrong magic, bad tensor table
        raise ResourceError(f"not a readable GGUF adapter ({type(exc).__name__}: {exc})",
                            source=str(path)) from None

    def field(key: str):
        f = reader.fields.get(key)
        if f is None:
            return None
        try:
            value = f.parts[f.data[0]]
            return bytes(value).decode("utf-8") if f.types[0] == gguf.GGUFValueType.STRING \
                else value.tolist()[0]
        except (IndexError, UnicodeDecodeError, ValueError) as exc:
            raise ResourceError(f"damaged GGUF metadata field {key} ({exc})",
                                source=str(path)) from None

    recorded = _recorded_sha256(path)
    if recorded is not None and recorded != sha256_file(path):  # hashed afresh: ~20 ms
        raise ResourceError(f"the file does not match the sha256 that {path.parent.name}/"
                            f"training.json records for it (damaged or replaced)",
                            source=str(path))
    if field("general.type") != "adapter" or field("adapter.type") != "lora":
        raise ResourceError("not a LoRA adapter (general.type / adapter.type)", source=str(path))
    base = field("sgdt.base_sha256")
    if not base:
        raise ResourceError("the adapter does not record its base model (sgdt.base_sha256)",
                            source=str(path))
    names = [t.name for t in reader.tensors]
    a = [t for t in reader.tensors if t.name.endswith(".lora_a")]
    if not a or len(names) != 2 * len(a):
        raise ResourceError("the adapter's tensors are not lora_a/lora_b pairs", source=str(path))
    rank = int(min(a[0].shape))
    return AdapterInfo(path, str(base), rank, float(field("adapter.lora.alpha") or 0.0),
                       len(names), str(field("general.name") or path.stem))


def _recorded_sha256(path: Path) -> str | None:
    """The adapter_sha256 that distill-planner's training.json beside ``path`` records, if any
    (a hand-made adapter without one is taken as it is)."""
    record = path.parent / "training.json"
    if path.name != ADAPTER_FILE or not record.is_file():
        return None
    try:
        value = json.loads(record.read_text()).get("adapter_sha256")
    except (OSError, ValueError, AttributeError):
        raise ResourceError("unreadable training.json beside the adapter",
                            source=str(record)) from None
    return value if isinstance(value, str) else None


def family_adapter(problem_text: str) -> str:
    """The shipped adapter (a folder of checkpoints/) that a problem's task family plans with:
    its family's ``planner_adapter`` (:class:`sgdt.symbolic.tasks.TaskFamily`), found by the
    problem's ``(:domain ...)``; :data:`DEFAULT_ADAPTER` for a domain no family plans in."""
    return _of_family(problem_text, "planner_adapter", DEFAULT_ADAPTER)


def family_decoding(problem_text: str) -> str:
    """The decoding a problem's task family plans with by default (its ``planner_decoding``);
    ``free`` for a domain no family plans in."""
    return _of_family(problem_text, "planner_decoding", "free")


def family_replan_adapter(problem_text: str) -> str:
    """The shipped adapter of execution replans for a problem's task family (its
    ``replan_adapter``); :data:`DEFAULT_REPLAN_ADAPTER` for a domain no family plans in."""
    return _of_family(problem_text, "replan_adapter", DEFAULT_REPLAN_ADAPTER)


def _of_family(problem_text: str, field: str, default: str) -> str:
    """The ``field`` of the task family whose domain the problem names, else ``default``."""
    from sgdt.symbolic.pddl import problem_domain_name
    from sgdt.symbolic.tasks import family_of_domain

    name = problem_domain_name(problem_text)
    try:
        return getattr(family_of_domain(name), field) if name else default
    except InputError:
        return default


def default_adapter(name: str = DEFAULT_ADAPTER) -> Path | None:
    """The shipped adapter ``name`` (a folder of checkpoints/), if this installation has it."""
    try:
        path = data_dir("checkpoints") / name / ADAPTER_FILE
    except ResourceError:
        return None
    return path if path.is_file() else None


def resolve_adapter(adapter: str | os.PathLike | None, model_path: Path,
                    embedded_sha256: str | None = None,
                    default: str = DEFAULT_ADAPTER) -> AdapterInfo | None:
    """The adapter to apply on ``model_path``: ``None``/"default" -> the shipped one (``default``,
    else :data:`DEFAULT_ADAPTER` if this installation lacks it) when the model is the embedded
    one (``embedded_sha256`` given; none otherwise), "none" -> no adapter, else a path. An
    adapter whose recorded base differs from the model's sha256 is refused."""
    if adapter is not None and str(adapter).lower() == "none":
        return None
    explicit = adapter is not None and str(adapter).lower() != "default"
    if not explicit:
        path = default_adapter(default) or default_adapter()
        if path is None or embedded_sha256 is None:
            return None
        info = read_adapter(path)
    else:
        info = read_adapter(adapter)
    actual = embedded_sha256 or sha256_file(model_path, remember=True)
    if info.base_sha256 != actual:
        raise ResourceError(
            f"the adapter was trained on a base model with sha256 {info.base_sha256[:16]}..., but "
            f"{model_path} has sha256 {actual[:16]}...; pass the model it was trained on, or "
            f"--adapter none", source=str(info.path))
    return info
