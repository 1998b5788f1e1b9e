"""Bad input raises sparsecast.Error (a RuntimeError) with the command line's one-line message."""
import numpy as np
import pytest

import sparsecast


def test_error_is_runtime_error():
    assert issubclass(sparsecast.Error, RuntimeError)


@pytest.mark.parametrize("call", [
    lambda d: sparsecast.open(d["dir"] / "missing.scv"),
    lambda d: sparsecast.open(d["dir"] / "noname.raw"),  # no dims/type in the name, none given
    lambda d: sparsecast.render(np.zeros((4, 4, 4), np.int32)),  # no such voxel type
    lambda d: sparsecast.render(np.zeros((4, 4), np.uint8)),  # not a volume
    lambda d: sparsecast.render(d["raw"], sampling="fast"),
    lambda d: sparsecast.render(d["raw"], sampling=1e9),  # out of range, as --sampling
    lambda d: sparsecast.render(d["raw"], view="+w"),
    lambda d: sparsecast.render(d["raw"], size=(0, 10)),
    lambda d: sparsecast.render(d["raw"], tf="ramp:9:1"),
    lambda d: sparsecast.render(d["raw"], blend="sum"),
    lambda d: sparsecast.render(d["raw"], eye=(1, 2, 3), at=(1, 2, 3)),
    lambda d: sparsecast.render(d["scv"], channels=[3]),
    lambda d: sparsecast.render(),
    lambda d: sparsecast.Scene.load(str(d["raw"])),  # not JSON
    lambda d: sparsecast.convert(d["raw"], d["dir"] / "no" / "such" / "dir.scv"),
    lambda d: sparsecast.convert(d["scv"], d["dir"] / "again.scv"),
    lambda d: sparsecast.export(d["scv"], d["dir"] / "x.raw", level=99),
    lambda d: sparsecast.export(d["scv"], d["dir"] / "x.raw", zarr_version=3),
])
def test_bad_input_raises_error(data, call):
    (data["dir"] / "noname.raw").write_bytes(b"\0" * 64)
    with pytest.raises(sparsecast.Error) as e:
        call(data)
    message = str(e.value)
    assert message and "\n" not in message


def test_unknown_keyword_is_type_error(data):
    with pytest.raises(TypeError):
        sparsecast.render(data["raw"], shadng=True)
