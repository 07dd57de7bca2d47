"""The pickle-free ``.pth`` reader gives what ``torch.load(weights_only=True)`` gives for
state dicts, and refuses anything else without running it."""

from __future__ import annotations

import collections
import io

import numpy as np
import pytest
import torch

from esdrl.rl.pth_reader import read_state_dict


def _saved(obj: object) -> bytes:
    buf = io.BytesIO()
    torch.save(obj, buf)
    return buf.getvalue()


def test_state_dicts_of_every_common_dtype_and_layout_read_as_torch_reads_them() -> None:
    g = torch.Generator().manual_seed(0)
    base = torch.randn(6, 5, generator=g)
    sd = collections.OrderedDict([
        ("w", base), ("wt", base.t()), ("slice", base[1:4, ::2]), ("f64", base.double()),
        ("f16", base.half()), ("i64", torch.arange(7)), ("i32", torch.arange(3).int()),
        ("b", base > 0), ("scalar", torch.tensor(3.5)), ("empty", torch.zeros(0, 4)),
    ])
    sd.update(torch.nn.Sequential(torch.nn.Linear(5, 3), torch.nn.LayerNorm(3)).state_dict())
    raw = _saved(sd)
    oracle = torch.load(io.BytesIO(raw), weights_only=True)
    ours = read_state_dict(raw)
    assert list(ours) == list(oracle)
    for k, v in oracle.items():
        np.testing.assert_array_equal(ours[k], v.numpy(), err_msg=k)
        assert ours[k].dtype == v.numpy().dtype and ours[k].shape == tuple(v.shape)


@pytest.mark.parametrize(("obj", "message"), [
    ({"w": collections.Counter("ab")}, r"refers to 'collections\.Counter'"),
    ([torch.zeros(2)], "expected a dict"),
    ({"w": 1.5}, "are not tensors"),
])
def test_anything_but_a_plain_state_dict_is_refused(obj: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        read_state_dict(_saved(obj))


def test_a_legacy_or_truncated_file_is_an_error_not_a_crash() -> None:
    raw = _saved({"w": torch.zeros(3)})
    with pytest.raises(ValueError, match="not torch's zip format"):
        read_state_dict(raw[: len(raw) // 2])
    buf = io.BytesIO()
    torch.save({"w": torch.zeros(3)}, buf, _use_new_zipfile_serialization=False)
    with pytest.raises(ValueError, match="legacy"):
        read_state_dict(buf.getvalue())
