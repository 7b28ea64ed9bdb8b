"""The base model to train on: the GGUF's own weights, dequantised to float32 by transformers.

Converting the GGUF takes about 45 s (its 262k-token vocabulary is parsed in Python), so the
converted model is cached under sgdt's cache (``hf/<sha256>-transformers-<version>/``, float32
safetensors with the tokenizer) and checked file by file against the sha256s its mark records
before it is used; an entry that is missing, damaged or unreadable is converted again and
replaced whole.
"""

from __future__ import annotations

import copy
import json
import logging
import os
import shutil
from pathlib import Path

from sgdt.data import cache_dir
from sgdt.errors import ResourceError
from sgdt.io import ensure_room, pid_alive, sha256_file, temp_beside
from sgdt.planner.backend import embedded_sha256

CONVERTED_MARK = "sgdt-converted.json"  # in a cache entry: its base's sha256 and its files' sha256s
_BASES: dict[str, tuple] = {}  # resolved GGUF path -> (tokenizer, model) converted in this process


def load_base(model_path: Path, threads: int, base_sha256: str | None = None):
    """(tokenizer, float32 model) of the GGUF at ``model_path``: converted once per process
    (from the cache when it holds an intact entry) on ``threads`` torch threads. LoRA injection
    changes a model in place, so callers get deep copies."""
    import torch

    torch.set_num_threads(threads)
    key = str(Path(model_path).resolve())
    if key not in _BASES:
        sha = (base_sha256 or embedded_sha256(Path(model_path))
               or sha256_file(model_path, remember=True))
        _BASES[key] = _converted(Path(model_path), sha)
    tok, model = _BASES[key]
    return tok, copy.deepcopy(model)


def converted_folder(base_sha256: str) -> Path:
    """Where the converted base model with this GGUF sha256 is cached."""
    import transformers

    return cache_dir() / "hf" / f"{base_sha256[:16]}-transformers-{transformers.__version__}"


def _converted(model_path: Path, base_sha256: str):
    """The converted model from the cache, else converted now and cached (a folder staged
    beside the cache entry and renamed into place, so a half-written copy is never used)."""
    folder = converted_folder(base_sha256)
    loaded = _load_converted(folder, base_sha256)
    if loaded is not None:
        return loaded
    tok, model = _convert(model_path)
    try:
        _save_converted(folder, tok, model, base_sha256)
    except Exception:  # noqa: BLE001 - caching is a saving, not a duty: no room, no access, ...
        pass  # ... and this process still has its model
    return tok, model


def _load_converted(folder: Path, base_sha256: str):
    """(tokenizer, model) of a cache entry, or None if it is not intact or does not load."""
    import torch
    from transformers import AutoModelForCausalLM, AutoTokenizer

    if not _intact(folder, base_sha256):
        return None  # missing or damaged: converted again and replaced
    try:
        _quiet_transformers()
        tok = AutoTokenizer.from_pretrained(str(folder))
        model = AutoModelForCausalLM.from_pretrained(str(folder), dtype=torch.float32)
    except Exception:  # noqa: BLE001 - any unreadable cache entry is rebuilt from the GGUF
        return None
    return tok, model


def _intact(folder: Path, base_sha256: str) -> bool:
    """Whether the entry's mark names this base and every file it lists has its sha256."""
    try:
        mark = json.loads((folder / CONVERTED_MARK).read_text())
        return (mark.get("base_sha256") == base_sha256 and bool(mark["files"])
                and all(sha256_file(folder / name) == digest
                        for name, digest in mark["files"].items()))
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return False


def _save_converted(folder: Path, tok, model, base_sha256: str) -> None:
    """Stage the entry, then rename it into place. An entry already there (one that did not
    load) is first renamed aside, so no reader ever sees a folder half-replaced."""
    from safetensors.torch import save_model

    folder.parent.mkdir(parents=True, exist_ok=True)
    for stale in folder.parent.glob(f".{folder.name}.*.tmp"):  # left by a killed process
        if not pid_alive(stale.name.split(".")[-3]):
            shutil.rmtree(stale, ignore_errors=True)
    weights = sum(t.numel() * t.element_size() for t in model.state_dict().values())
    ensure_room(folder.parent, weights + (64 << 20), "the converted base model")
    staging, aside = temp_beside(folder), temp_beside(folder, ".old")
    try:
        # transformers refuses save_pretrained on a model read from a GGUF (it still carries
        # the GGUF quantizer): the float32 weights and the config without it are what is kept
        staging.mkdir()
        save_model(model, str(staging / "model.safetensors"))
        config = model.config.to_dict()
        config.pop("quantization_config", None)
        (staging / "config.json").write_text(json.dumps(config, indent=1) + "\n")
        tok.save_pretrained(str(staging))
        files = {p.name: sha256_file(p) for p in sorted(staging.iterdir()) if p.is_file()}
        (staging / CONVERTED_MARK).write_text(json.dumps(
            {"base_sha256": base_sha256, "files": files}, indent=1) + "\n")
        try:
            os.rename(staging, folder)
        except OSError:  # an entry is there: move it aside (atomic), then put ours in place
            os.rename(folder, aside)
            os.rename(staging, folder)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
        shutil.rmtree(aside, ignore_errors=True)


def _quiet_transformers() -> None:
    """No progress bars, warnings or network look-ups from transformers."""
    from transformers.utils import logging as hf_logging

    hf_logging.set_verbosity_error()
    hf_logging.disable_progress_bar()
    logging.getLogger("transformers").setLevel(logging.ERROR)
    os.environ.setdefault("HF_HUB_OFFLINE", "1")


def _convert(model_path: Path):
    """(tokenizer, float32 model) read from the GGUF; ResourceError (exit 6) if it cannot be."""
    import torch
    from transformers import AutoModelForCausalLM, AutoTokenizer

    _quiet_transformers()
    try:
        tok = AutoTokenizer.from_pretrained(str(model_path.parent), gguf_file=model_path.name)
        model = AutoModelForCausalLM.from_pretrained(str(model_path.parent),
                                                     gguf_file=model_path.name,
                                                     dtype=torch.float32)
    except Exception as exc:
        raise ResourceError(f"transformers could not load the GGUF ({type(exc).__name__}: {exc})",
                            source=str(model_path)) from None
    return tok, model
