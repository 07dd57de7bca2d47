"""Read a torch ``state_dict`` file (``.pth``, torch's zip format) without unpickling.

A ``.pth`` written by ``torch.save`` is a zip: ``<name>/data.pkl`` describes the dict (a
pickle program) and ``<name>/data/<key>`` hold the raw tensor bytes. Unpickling
``data.pkl`` means running that program, which may call anything it names. Here the
program is only *parsed* (:func:`pickletools.genops` decodes opcodes and never executes)
and evaluated by a small stack machine that knows a dozen opcodes and three callables:
``collections.OrderedDict``, ``torch._utils._rebuild_tensor_v2`` and the storage types.
Any other global, or any other opcode, is an error naming it. The result is plain numpy.

This is for state dicts of float/int tensors as ``torch.save(module.state_dict())``
writes them (what Stable-Baselines3 puts in its ``policy.pth``); it is not a general
torch loader.
"""

from __future__ import annotations

import io
import zipfile
from collections.abc import Callable
from pickletools import genops  # decodes opcodes only: it cannot call anything
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["read_state_dict"]

_STORAGE_DTYPES = {
    "FloatStorage": np.float32, "DoubleStorage": np.float64, "HalfStorage": np.float16,
    "LongStorage": np.int64, "IntStorage": np.int32, "ShortStorage": np.int16,
    "CharStorage": np.int8, "ByteStorage": np.uint8, "BoolStorage": np.bool_,
}
_PUSH_ARG = {"BININT", "BININT1", "BININT2", "LONG1", "BINFLOAT", "BINUNICODE",
             "SHORT_BINUNICODE", "BINUNICODE8", "BINBYTES", "SHORT_BINBYTES"}
_IGNORED = {"PROTO", "FRAME"}


class _Mark:
    pass


class _Storage:
    def __init__(self, dtype: Any) -> None:
        self.dtype = dtype


def _rebuild_tensor(storage: NDArray[Any], offset: int, size: tuple[int, ...],
                    stride: tuple[int, ...], *_: Any) -> NDArray[Any]:
    """``torch._utils._rebuild_tensor_v2`` for a CPU storage held as a 1-D array."""
    n = int(np.prod(size)) if size else 1
    if n and offset + sum((s - 1) * st for s, st in zip(size, stride, strict=True)) >= len(
            storage):
        raise ValueError(f"tensor of size {size}, stride {stride} at offset {offset} runs "
                         f"past its storage of {len(storage)} elements")
    view = np.lib.stride_tricks.as_strided(
        storage[offset:], shape=size, strides=[st * storage.itemsize for st in stride])
    return np.array(view)  # a copy, detached from the archive's bytes


def read_state_dict(data: bytes, *, source: str = "state dict") -> dict[str, NDArray[Any]]:
    """The tensors of a ``torch.save``-d state dict, as numpy arrays, executing nothing."""
    try:
        z = zipfile.ZipFile(io.BytesIO(data))
    except zipfile.BadZipFile:
        raise ValueError(f"{source}: not torch's zip format (legacy .pth files are "
                         "refused)") from None
    with z:
        names = z.namelist()
        pkl = [n for n in names if n.endswith("/data.pkl")]
        if len(pkl) != 1:
            raise ValueError(f"{source}: expected one */data.pkl entry, found {pkl}")
        prefix = pkl[0][: -len("data.pkl")]
        order = prefix + "byteorder"
        if order in names and z.read(order).strip() != b"little":
            raise ValueError(f"{source}: byte order {z.read(order)!r} is not supported")
        program = z.read(pkl[0])

        def storage(pid: Any) -> NDArray[Any]:
            ok = (isinstance(pid, tuple) and len(pid) == 5 and pid[0] == "storage"
                  and isinstance(pid[1], _Storage))
            if not ok:
                raise ValueError(f"{source}: unexpected persistent id {pid!r}")
            _, st, key, _location, numel = pid
            raw = z.read(f"{prefix}data/{key}")
            arr = np.frombuffer(raw, dtype=np.dtype(st.dtype).newbyteorder("<"))
            if arr.size != numel:
                raise ValueError(f"{source}: storage {key} holds {arr.size} elements, "
                                 f"expected {numel}")
            return arr

        result = _evaluate(program, storage, source)
    if not isinstance(result, dict):
        raise ValueError(f"{source}: holds {type(result).__name__}, expected a dict")
    bad = [k for k, v in result.items() if not isinstance(v, np.ndarray)]
    if bad:
        raise ValueError(f"{source}: entries {bad[:4]} are not tensors")
    return result


def _global(name: str, source: str) -> Any:
    if name == "collections OrderedDict":
        return dict
    if name == "torch._utils _rebuild_tensor_v2":
        return _rebuild_tensor
    module, _, attr = name.partition(" ")
    if module == "torch" and attr in _STORAGE_DTYPES:
        return _Storage(_STORAGE_DTYPES[attr])
    raise ValueError(f"{source}: refers to {name.replace(' ', '.')!r}, which a plain state "
                     "dict never does; refusing it")


def _evaluate(program: bytes, storage: Callable[[Any], NDArray[Any]], source: str) -> Any:
    """Run the pickle opcodes of a state dict on a stack, with only known callables."""
    stack: list[Any] = []
    memo: dict[int, Any] = {}

    def pop_mark() -> list[Any]:
        for i in range(len(stack) - 1, -1, -1):
            if isinstance(stack[i], _Mark):
                items = stack[i + 1:]
                del stack[i:]
                return items
        raise ValueError(f"{source}: malformed program (no MARK)")

    try:
        for op, arg, _pos in genops(program):
            name = op.name
            if name in _IGNORED:
                continue
            if name in _PUSH_ARG:
                stack.append(arg)
            elif name == "STOP":
                return stack.pop()
            elif name == "MARK":
                stack.append(_Mark())
            elif name in ("EMPTY_DICT", "EMPTY_TUPLE", "EMPTY_LIST"):
                stack.append({} if name == "EMPTY_DICT" else () if name == "EMPTY_TUPLE"
                             else [])
            elif name == "NONE":
                stack.append(None)
            elif name in ("NEWTRUE", "NEWFALSE"):
                stack.append(name == "NEWTRUE")
            elif name == "TUPLE":
                stack.append(tuple(pop_mark()))
            elif name in ("TUPLE1", "TUPLE2", "TUPLE3"):
                n = int(name[-1])
                items = stack[-n:]
                del stack[-n:]
                stack.append(tuple(items))
            elif name in ("BINPUT", "LONG_BINPUT"):
                memo[int(str(arg))] = stack[-1]
            elif name == "MEMOIZE":
                memo[len(memo)] = stack[-1]
            elif name in ("BINGET", "LONG_BINGET"):
                stack.append(memo[int(str(arg))])
            elif name == "GLOBAL":
                stack.append(_global(str(arg), source))
            elif name == "STACK_GLOBAL":
                attr, module = stack.pop(), stack.pop()
                stack.append(_global(f"{module} {attr}", source))
            elif name == "BINPERSID":
                stack.append(storage(stack.pop()))
            elif name == "REDUCE":
                args, func = stack.pop(), stack.pop()
                if (func is not dict and func is not _rebuild_tensor) or not isinstance(
                        args, tuple):
                    raise ValueError(f"{source}: call of {func!r} refused")
                stack.append(func(*args))
            elif name == "BUILD":
                stack.pop()  # OrderedDict's state: the _metadata attribute (versions only)
                if not isinstance(stack[-1], dict):
                    raise ValueError(f"{source}: BUILD on {type(stack[-1]).__name__} refused")
            elif name == "SETITEM":
                value, key = stack.pop(), stack.pop()
                stack[-1][key] = value
            elif name == "SETITEMS":
                items = pop_mark()
                target = stack[-1]
                for k, v in zip(items[::2], items[1::2], strict=True):
                    target[k] = v
            elif name in ("APPEND", "APPENDS"):
                items = [stack.pop()] if name == "APPEND" else pop_mark()
                stack[-1].extend(items)
            else:
                raise ValueError(f"{source}: pickle opcode {name} is not allowed here")
    except (IndexError, KeyError, TypeError) as err:
        raise ValueError(f"{source}: malformed state dict ({err!r})") from None
    raise ValueError(f"{source}: program ended without STOP")
