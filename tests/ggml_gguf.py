"""A GGUF's metadata through ggml's own GGUF code (the ``gguf_*`` functions of the
libggml-base that llama-cpp-python ships), which reads it in C: the gguf package's reader
takes about 17 s over the embedded model's 262k-word vocabulary. A copy with one string set
writes the new metadata (ggml pads it to the file's alignment) and then the tensor data
unread (the tensors' offsets are relative to the data section); a tensor's raw bytes are
read at their offset."""

from __future__ import annotations

import ctypes
import shutil
from pathlib import Path


class _InitParams(ctypes.Structure):  # struct gguf_init_params
    _fields_ = [("no_alloc", ctypes.c_bool), ("ctx", ctypes.POINTER(ctypes.c_void_p))]


def _lib() -> ctypes.CDLL:
    import llama_cpp

    lib = ctypes.CDLL(str(Path(llama_cpp.__file__).parent / "lib" / "libggml-base.so"))
    lib.gguf_init_from_file.restype = ctypes.c_void_p
    lib.gguf_init_from_file.argtypes = [ctypes.c_char_p, _InitParams]
    lib.gguf_set_val_str.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_char_p]
    lib.gguf_write_to_file.restype = ctypes.c_bool
    lib.gguf_write_to_file.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_bool]
    lib.gguf_get_data_offset.restype = ctypes.c_size_t
    lib.gguf_get_data_offset.argtypes = [ctypes.c_void_p]
    lib.gguf_get_alignment.restype = ctypes.c_size_t
    lib.gguf_get_alignment.argtypes = [ctypes.c_void_p]
    lib.gguf_find_tensor.restype = ctypes.c_int64
    lib.gguf_find_tensor.argtypes = [ctypes.c_void_p, ctypes.c_char_p]
    for name in ("gguf_get_tensor_offset", "gguf_get_tensor_size"):
        getattr(lib, name).restype = ctypes.c_size_t
        getattr(lib, name).argtypes = [ctypes.c_void_p, ctypes.c_int64]
    lib.gguf_get_tensor_type.restype = ctypes.c_int
    lib.gguf_get_tensor_type.argtypes = [ctypes.c_void_p, ctypes.c_int64]
    lib.gguf_free.argtypes = [ctypes.c_void_p]
    return lib


def _open(lib: ctypes.CDLL, path: Path) -> int:
    ctx = lib.gguf_init_from_file(str(path).encode(), _InitParams(True, None))
    if not ctx:
        raise OSError(f"ggml could not read {path}")
    return ctx


def tensor_bytes(path: Path, names: list[str]) -> dict[str, tuple]:
    """name -> (its raw bytes as a uint8 array, its ggml type number), for each of ``names``."""
    import numpy as np

    lib = _lib()
    ctx = _open(lib, path)
    try:
        data = np.memmap(path, dtype=np.uint8, mode="r")
        base, out = lib.gguf_get_data_offset(ctx), {}
        for name in names:
            i = lib.gguf_find_tensor(ctx, name.encode())
            if i < 0:
                raise KeyError(f"no tensor {name} in {path}")
            start = base + lib.gguf_get_tensor_offset(ctx, i)
            out[name] = (np.array(data[start:start + lib.gguf_get_tensor_size(ctx, i)]),
                         lib.gguf_get_tensor_type(ctx, i))
        return out
    finally:
        lib.gguf_free(ctx)


def copy_with_string(src: Path, dst: Path, key: str, value: str) -> None:
    """Write ``dst``: the GGUF ``src`` with the string ``key`` set to ``value``."""
    lib = _lib()
    ctx = _open(lib, src)
    try:
        data_offset, alignment = lib.gguf_get_data_offset(ctx), lib.gguf_get_alignment(ctx)
        lib.gguf_set_val_str(ctx, key.encode(), value.encode())
        meta = dst.with_name(dst.name + ".meta")
        if not lib.gguf_write_to_file(ctx, str(meta).encode(), True):
            raise OSError(f"ggml could not write {meta}")
    finally:
        lib.gguf_free(ctx)
    if meta.stat().st_size % alignment:  # the data section must start right after it
        raise OSError(f"{meta}: the metadata does not end on a {alignment}-byte boundary")
    with open(src, "rb") as data, open(meta, "ab") as out:
        data.seek(data_offset)
        shutil.copyfileobj(data, out, 1 << 24)
    meta.replace(dst)
