"""convert and export: progress, the same file as the command line's, and Ctrl-C leaves nothing."""
import os
import signal
import threading

import numpy as np
import pytest

import sparsecast
from conftest import cli


def leftovers(folder, stem):
    return [n for n in os.listdir(folder) if n.startswith(stem)]


def test_convert_equals_cli_and_reports_progress(data, tmp_path):
    calls = []
    stats = sparsecast.convert(data["raw"], tmp_path / "py.scv", progress=lambda d, t: calls.append((d, t)),
                               spacing=(2, 1, 1))
    cli("convert", data["raw"], "-o", tmp_path / "cli.scv", "--spacing", "1,1,2")
    # The same file as the command's but for the metadata's "created" time (seconds apart under load).
    py_bytes, cli_bytes = (tmp_path / "py.scv").read_bytes(), (tmp_path / "cli.scv").read_bytes()
    assert len(py_bytes) == len(cli_bytes)
    a, b = sparsecast.open(tmp_path / "py.scv"), sparsecast.open(tmp_path / "cli.scv")
    assert {k: v for k, v in a.metadata.items() if k != "created"} == {k: v for k, v in b.metadata.items() if k != "created"}
    stamp = a.metadata["created"].encode()
    at = py_bytes.find(stamp)
    assert at > 0 and py_bytes[:at] == cli_bytes[:at]  # everything before the timestamp: bricks, summaries
    for la, lb in zip(a.levels, b.levels):
        assert np.array_equal(np.asarray(la), np.asarray(lb))
    assert calls and calls[-1][0] == calls[-1][1] == 32 and stats["levels"] >= 2
    v = sparsecast.open(tmp_path / "py.scv")
    assert v.spacing == (2.0, 1.0, 1.0)


def test_export_zarr_equals_cli(data, tmp_path):
    sparsecast.export(data["scv"], tmp_path / "py.zarr")
    cli("export", data["scv"], "-o", tmp_path / "cli.zarr")
    for root, _, files in os.walk(tmp_path / "cli.zarr"):
        for f in files:
            rel = os.path.relpath(os.path.join(root, f), tmp_path / "cli.zarr")
            if f == ".zattrs":
                continue  # holds the store's name
            assert (tmp_path / "py.zarr" / rel).read_bytes() == (tmp_path / "cli.zarr" / rel).read_bytes(), rel


def stop_with(exc):
    def progress(done, total):
        if done >= 1:
            raise exc
    return progress


@pytest.mark.parametrize("exc", [KeyboardInterrupt, ValueError("stop")])
def test_interrupted_convert_leaves_no_file(data, tmp_path, exc):
    with pytest.raises(type(exc) if isinstance(exc, BaseException) else exc):
        sparsecast.convert(data["raw"], tmp_path / "out.scv", progress=stop_with(exc))
    assert leftovers(tmp_path, "out") == []


def test_sigint_during_convert_leaves_no_file(data, tmp_path):
    # A real Ctrl-C: SIGINT to this process while the conversion runs (Python's own handler raises
    # KeyboardInterrupt on the main thread, which the convert's supervisor notices).
    sent = []

    def progress(done, total):
        if not sent:
            sent.append(done)
            threading.Timer(0.0, os.kill, (os.getpid(), signal.SIGINT)).start()
            threading.Event().wait(0.3)  # let it arrive while the convert is still running

    with pytest.raises(KeyboardInterrupt):
        sparsecast.convert(data["raw"], tmp_path / "sig.scv", progress=progress)
    assert sent and leftovers(tmp_path, "sig") == []


def test_interrupted_export_leaves_nothing(data, tmp_path):
    with pytest.raises(KeyboardInterrupt):
        sparsecast.export(data["scv"], tmp_path / "e.zarr", progress=stop_with(KeyboardInterrupt))
    with pytest.raises(KeyboardInterrupt):
        sparsecast.export(data["scv"], tmp_path / "e.raw", progress=stop_with(KeyboardInterrupt))
    assert leftovers(tmp_path, "e.") == []
