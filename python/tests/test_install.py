"""`cmake --install` into a prefix gives an importable package (no network), napari's entry point
included."""
import os
import subprocess
import sys

import pytest

from conftest import ROOT

BUILD = os.environ.get("SPARSECAST_BUILD_DIR", os.path.join(ROOT, "build"))
CMAKE = os.environ.get("SPARSECAST_CMAKE", "cmake")


def test_install_into_prefix(tmp_path):
    if not os.path.exists(os.path.join(BUILD, "cmake_install.cmake")):
        pytest.skip(f"no build folder at {BUILD} to install from")
    prefix = tmp_path / "prefix"
    subprocess.run([CMAKE, "--install", BUILD, "--prefix", str(prefix)], check=True, capture_output=True)
    site = prefix / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / "dist-packages"
    assert (prefix / "bin" / "sparsecast").exists()
    code = ("import sparsecast, numpy, importlib.metadata as m; v = numpy.zeros((4, 4, 4), numpy.uint8); v[1:3] = 200;"
            "assert sparsecast.render(v, size=(4, 4), tf='ramp:0:255', view='+z')[..., :3].max() > 0;"
            "assert any(e.group == 'napari.manifest' for e in m.distribution('sparsecast').entry_points);"
            "print(sparsecast.__file__)")
    env = dict(os.environ, PYTHONPATH=str(site))
    r = subprocess.run([sys.executable, "-c", code], env=env, cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().startswith(str(site))
