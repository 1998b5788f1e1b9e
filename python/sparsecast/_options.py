"""Keyword arguments -> the scene file's form (docs/scenes.md), which the C++ side hands to the one
scene parser (scene_desc_from_json): the same typed values, checks and messages as a scene file
and the command line. Axes: sizes and spacings of arrays are numpy's (z, y, x); positions in the
world (eye, at, up, clip) are (x, y, z) as on the command line and in scene files."""

_CAMERA = ("view", "eye", "at", "up", "fov", "ortho", "ortho_height")
_QUALITY = ("sampling", "ess", "filter", "cells", "block", "ert", "ert_threshold")
# The command line's effect switches (--shading on|off, --jitter on|off|SEED,
# --gradient-opacity M:F,...|off): they override parts of the scene's effects, as there.
_OVERRIDES = ("shading", "jitter", "gradient_opacity")


def _zyx_to_xyz(value, name, where):
    v = list(value)
    if len(v) != 3:
        raise TypeError(f"{where}: {name} must be (z, y, x)")
    return [v[2], v[1], v[0]]


def _tf(value):
    # "ramp:LO:HI" or a file path, {"points": [...]}, or the points themselves.
    if isinstance(value, (str, dict)):
        return value
    if hasattr(value, "__fspath__"):
        import os
        return os.fspath(value)
    return {"points": [list(p) for p in value]}


def scene_dict(options, where):
    """Maps keyword arguments to {section: value} in the scene file's form, plus "_overrides"
    for the effect switches; None values are left out (not given)."""
    d = {}
    for key, value in options.items():
        if value is None:
            continue
        if key == "size":
            w, h = value
            d["image"] = {"width": w, "height": h}
        elif key in _CAMERA:
            d.setdefault("camera", {})[key] = list(value) if key in ("eye", "at", "up") else value
        elif key == "tf":
            d["transfer_function"] = _tf(value)
        elif key in _QUALITY:
            d.setdefault("quality", {})[key] = value
        elif key == "residency":
            d.setdefault("residency", {})["mode"] = value
        elif key in ("budget", "max_image_bytes"):
            d.setdefault("residency", {})[key] = value
        elif key in ("device", "blend", "description", "effects"):
            d[key] = value
        elif key == "channels":
            items = list(value)
            if all(isinstance(i, int) and not isinstance(i, bool) for i in items):
                d["shown_channels"] = items  # which channels are drawn, in order
            else:
                d["channels"] = items  # looks: [{"index": I, "color": ..., "window": ...}, ...]
        elif key == "overlays":
            # ("scale_bar", "axes", "colorbar"), "scale-bar,axes" as the command line writes it,
            # "none", or the scene file's object ({"scale_bar": True, ...})
            if isinstance(value, dict):
                d.setdefault("overlays", {}).update(value)
            else:
                names = value.split(",") if isinstance(value, str) else list(value)
                o = d.setdefault("overlays", {})
                for n in ("scale_bar", "axes", "colorbar"):
                    o[n] = False
                for n in names:
                    n = n.strip().replace("-", "_")
                    if n == "none":
                        continue
                    if n not in o:
                        raise ValueError(f"{where}: overlays are scale_bar, axes, colorbar or none, not '{n}'")
                    o[n] = True
        elif key == "scale_unit":
            d.setdefault("overlays", {})["unit"] = value
        elif key == "clip":
            d["clip"] = value if isinstance(value, dict) else {"box": [list(r) for r in value]}
        elif key == "spacing":
            d.setdefault("volume", {})["spacing"] = _zyx_to_xyz(value, key, where)
        elif key == "range":
            d.setdefault("volume", {})["range"] = list(value)
        elif key == "dims":
            d.setdefault("volume", {})["dims"] = _zyx_to_xyz(value, key, where)
        elif key == "dtype":
            import numpy
            d.setdefault("volume", {})["type"] = numpy.dtype(value).name
        elif key in _OVERRIDES:
            d.setdefault("_overrides", {})[key] = value
        else:
            raise TypeError(f"{where} got an unexpected keyword argument '{key}'")
    return d
