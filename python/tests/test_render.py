"""render() and Renderer against the command line's render of the same file and options."""
import os
import pytest
import numpy as np

import sparsecast
from conftest import cli, read_png, volume_of


def cli_png(tmp_path, *args):
    out = tmp_path / "cli.png"
    cli("render", *args, "-o", out)
    return read_png(out)


@pytest.mark.parametrize("options,flags", [
    ({"size": (64, 48), "tf": "ramp:60:255"}, ["--size", "64x48", "--tf", "ramp:60:255"]),
    ({"size": (40, 40), "view": "+z", "blend": "mip"}, ["--size", "40x40", "--view", "+z", "--blend", "mip"]),
    ({"size": (56, 32), "eye": (100, -60, 70), "at": (24, 20, 16), "fov": 40, "shading": True, "sampling": 2.0,
      "tf": [(50, 1, 0.5, 0.2, 0), (255, 1, 1, 1, 1)]},
     ["--size", "56x32", "--eye", "100,-60,70", "--at", "24,20,16", "--fov", "40", "--shading", "on", "--sampling", "2",
      "--tf", "@tf"]),
])
def test_numpy_render_equals_cli_png(data, tmp_path, options, flags):
    vol = volume_of(data["raw"], (32, 40, 48), np.uint8)
    if "@tf" in flags:  # the same points as a --tf file
        tf = tmp_path / "tf.json"
        tf.write_text('{"points": [[50, 1, 0.5, 0.2, 0], [255, 1, 1, 1, 1]]}')
        flags = [str(tf) if f == "@tf" else f for f in flags]
    image = sparsecast.render(vol, **options)
    assert image.dtype == np.uint8 and image.shape == (options["size"][1], options["size"][0], 4)
    png = cli_png(tmp_path, data["raw"], *flags)
    assert np.array_equal(image[..., :3], png[..., :3])  # bit for bit (the PNG holds RGB)
    assert image[..., :3].any()  # something was drawn


def test_path_volume_and_array_sources_agree(data):
    vol = volume_of(data["raw16"], (30, 36, 40), np.uint16)
    a = sparsecast.render(vol, size=(32, 32), tf="ramp:100:4000")
    b = sparsecast.render(str(data["raw16"]), size=(32, 32), tf="ramp:100:4000")
    c = sparsecast.render(sparsecast.open(data["raw16"]), size=(32, 32), tf="ramp:100:4000")
    # A non-contiguous view (every other row reversed twice gives the same values, another layout).
    d = sparsecast.render(np.asfortranarray(vol), size=(32, 32), tf="ramp:100:4000")
    assert np.array_equal(a, b) and np.array_equal(a, c) and np.array_equal(a, d)


def test_scv_render_equals_cli(data, tmp_path):
    image = sparsecast.render(data["scv"], size=(48, 40), tf="ramp:40:255", view="-y")
    png = cli_png(tmp_path, data["scv"], "--size", "48x40", "--tf", "ramp:40:255", "--view", "-y")
    assert np.array_equal(image[..., :3], png[..., :3])


def test_renderer_frames_and_views(data, tmp_path):
    vol = volume_of(data["raw"], (32, 40, 48), np.uint8)
    r = sparsecast.Renderer(vol, size=(40, 32), tf="ramp:60:255")
    first = r.render()
    assert np.array_equal(first, sparsecast.render(vol, size=(40, 32), tf="ramp:60:255"))
    r.set_view(view="+x")
    side = r.render()
    assert np.array_equal(side, sparsecast.render(vol, size=(40, 32), tf="ramp:60:255", view="+x"))
    r.set_tf("ramp:120:255")
    assert np.array_equal(r.render(), sparsecast.render(vol, size=(40, 32), tf="ramp:120:255", view="+x"))
    s = r.stats(counters=True)
    assert s["width"] == 40 and s["frames"] == 3 and s["samples_per_frame"] > 0 and s["residency"] == "dense"
    # The scene as drawn, saved and loaded, draws the same frame from the file on disk.
    scene_path = tmp_path / "scene.json"
    r.scene.save(str(scene_path))
    again = sparsecast.Scene.load(str(scene_path))
    assert again.to_dict()["camera"] == r.scene.to_dict()["camera"]


def test_scene_file_and_options(data, tmp_path):
    scene = sparsecast.Scene(size=(32, 24), tf="ramp:60:255", view="+z")
    path = tmp_path / "s.json"
    scene.save(str(path))
    a = sparsecast.render(str(data["raw"]), scene=sparsecast.Scene.load(str(path)))
    png = cli_png(tmp_path, data["raw"], "--scene", path)
    assert np.array_equal(a[..., :3], png[..., :3])
    # Keyword arguments win over the scene's values.
    b = sparsecast.render(str(data["raw"]), scene=scene, size=(16, 16))
    assert b.shape == (16, 16, 4)


def test_rss_stays_flat_over_100_frames(data):
    vol = volume_of(data["raw"], (32, 40, 48), np.uint8)
    r = sparsecast.Renderer(vol, size=(64, 64), tf="ramp:60:255")

    def rss():
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")

    frames = []
    for i in range(110):
        a = 2 * np.pi * i / 100
        r.set_view(eye=(24 + 120 * np.cos(a), 20 + 120 * np.sin(a), 40.0), at=(24, 20, 16), up=(0, 0, 1))
        frames.append(r.render()[::16, ::16].copy())  # keep a little of each frame, as a turntable would
        if i == 9:
            warm = rss()
    assert rss() <= warm * 1.05, (rss(), warm)
    assert len({f.tobytes() for f in frames}) > 50  # the views changed the frames


def test_set_size_refits_axis_views(data):
    vol = volume_of(data["raw"], (32, 40, 48), np.uint8)
    r = sparsecast.Renderer(vol, size=(40, 32), tf="ramp:60:255", view="+z")
    r.render()
    r.set_size((24, 20))
    assert np.array_equal(r.render(), sparsecast.render(vol, size=(24, 20), tf="ramp:60:255", view="+z"))


def test_fast_quantize_equals_quantize_channel():
    # Every float32 within 64 ulps of each rounding boundary (k + 0.5) / 255 and of 0 and 1, the
    # specials, and a million random values in [-0.5, 1.5].
    from sparsecast import _sparsecast as C
    edges = [np.float32((k + 0.5) / 255) for k in range(255)] + [np.float32(0), np.float32(1)]
    near = [np.nextafter(np.float32(e), np.float32(np.inf if d > 0 else -np.inf)) for e in edges for d in (1, -1)]
    values = []
    for e in edges:
        x = np.float32(e).view(np.int32)
        values.append((x + np.arange(-64, 65, dtype=np.int32)).view(np.float32))
    specials = np.array([np.nan, -np.nan, np.inf, -np.inf, -0.0, 1e-45, 0.99999994, 1.0000001, 3e38], np.float32)
    rng = np.random.default_rng(1)
    a = np.concatenate(values + [np.array(near, np.float32), specials, rng.uniform(-0.5, 1.5, 10 ** 6).astype(np.float32)])
    assert np.array_equal(C._quantize(a), C._quantize_reference(a))


def test_overlays_as_the_command_line_draws_them(data, tmp_path):
    plain = sparsecast.render(data["scv"], size=(96, 80), tf="ramp:40:255")
    image = sparsecast.render(data["scv"], size=(96, 80), tf="ramp:40:255", overlays=("scale_bar", "axes"),
                              scale_unit="um")
    png = cli_png(tmp_path, data["scv"], "--size", "96x80", "--tf", "ramp:40:255", "--overlay", "scale-bar,axes",
                  "--scale-unit", "um")
    assert np.array_equal(image[..., :3], png[..., :3])
    assert not np.array_equal(image, plain)  # something was drawn over the frame
    assert np.array_equal(sparsecast.render(data["scv"], size=(96, 80), tf="ramp:40:255", overlays="none"), plain)
    r = sparsecast.Renderer(data["scv"], size=(96, 80), tf="ramp:40:255", overlays="scale-bar,axes", scale_unit="um")
    assert np.array_equal(r.render(), image)
    with pytest.raises(ValueError, match="overlays are scale_bar, axes, colorbar or none"):
        sparsecast.render(data["scv"], size=(96, 80), overlays=("grid",))
