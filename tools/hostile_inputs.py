#!/usr/bin/env python3
"""Hostile-input sweep (issue 16): crafts inputs of every family the adversarial run used (forged
.scv records with valid CRCs, random flips and truncations, NRRD/raw/TIFF headers whose sizes lie,
deep or out-of-range JSON, absurd options; issue 27: outputs onto device nodes and FIFOs made with
mknod/mkfifo in the work directory, huge counts, same-file in/out, non-UTF-8 text), runs each through the command, and checks that it ends
in a correct result (exit 0) or one error line with exit 1 or 2, within 60 s and under 1 GiB of
peak memory (and that nodes, FIFOs and inputs a case must leave alone are intact afterwards).
Prints one row per case and a summary; exits 1 if any case breaks the rule. The device-node family
needs root (mknod); without it, it is skipped with a note.

  python3 tools/hostile_inputs.py [--exe build/sparsecast] [--flips 200] [--short]
The long form is not a test (it takes a few minutes); the regression tests for each case are in
tests/. --short (10 flips, a few cases of each input family) runs in CI as the cli test
HostileInputs.HostileInputsScriptShortFormPasses. Some cases carry a check of their own (the
converted voxels against tifffile's or nibabel's, or that the run must fail); families whose
Python modules are missing are skipped with a line saying so.
"""
import argparse, gzip, os, random, shutil, stat, struct, subprocess, sys, tempfile, time, zlib

LIMIT_S, LIMIT_MIB = 60, 1024


def run(exe, args, cwd):
    """Runs one case; returns (exit code or None on time-out, stderr, wall s, peak RSS MiB)."""
    start = time.monotonic()
    with tempfile.TemporaryFile() as err:
        p = subprocess.Popen([exe] + args, cwd=cwd, stdout=subprocess.DEVNULL, stderr=err)
        while True:  # wait4 gives this child's own peak RSS
            pid, status, usage = os.wait4(p.pid, os.WNOHANG)
            if pid:
                break
            if time.monotonic() - start > LIMIT_S:
                p.kill()
                pid, status, usage = os.wait4(p.pid, 0)
                status = None
                break
            time.sleep(0.005)
        wall = time.monotonic() - start
        p.returncode = 0  # reaped here; keep Popen from waiting again
        err.seek(0)
        text = err.read().decode(errors="replace")
    code = None if status is None else (os.WEXITSTATUS(status) if os.WIFEXITED(status) else -os.WTERMSIG(status))
    return code, text, wall, usage.ru_maxrss / 1024.0


class Scv:
    """A .scv file whose records are patched and re-encoded with valid CRCs (formats/scv.md)."""

    def __init__(self, data):
        self.b = bytearray(data)
        self.dir_off = struct.unpack_from("<Q", self.b, 120)[0]
        self.levels = struct.unpack_from("<I", self.b, 48)[0]

    def fix(self):
        struct.pack_into("<I", self.b, 128, zlib.crc32(bytes(self.b[:128])))
        tail = 16 + 72 * self.levels
        d = self.dir_off
        struct.pack_into("<I", self.b, d + tail + 16, zlib.crc32(bytes(self.b[d:d + tail + 16])))
        return bytes(self.b)

    def level(self, l):
        return self.dir_off + 16 + 72 * l

    def brick_entry(self, l, i):
        return struct.unpack_from("<Q", self.b, self.level(l) + 40)[0] + 32 * i

    def summary_entry(self, l, i):
        return struct.unpack_from("<Q", self.b, self.level(l) + 48)[0] + 16 * i


def tiff_header(width, height, strip_bytes, bigger=False):
    """A minimal little-endian TIFF with one 8-bit page of one strip (values patched in)."""
    entries = [(256, 4, 1, width), (257, 4, 1, height), (258, 3, 1, 8), (259, 3, 1, 1), (262, 3, 1, 1),
               (273, 4, 1, 8 + 2 + 12 * 9 + 4), (277, 3, 1, 1), (278, 4, 1, height), (279, 4, 1, strip_bytes)]
    ifd = struct.pack("<H", len(entries))
    for tag, typ, count, value in entries:
        ifd += struct.pack("<HHII", tag, typ, count, value) if typ == 4 else struct.pack("<HHIHH", tag, typ, count, value, 0)
    return b"II*\x00" + struct.pack("<I", 8) + ifd + struct.pack("<I", 0) + bytes(min(strip_bytes, 64))


# Issue 27, the output side: each family adds (family, name, argv) cases and, where the case must
# also leave something alone, (name, check) pairs run after the sweep (check() True when intact).

def output_node_cases(exe, w, cases, checks):
    """Outputs onto character devices (mknod c 1 3 and c 1 7 in the work directory, never the
    system's) and FIFOs: streamed in place or refused by name, the node never replaced."""
    p = lambda n: os.path.join(w, n)
    null, full, fifo, lonely = p("null"), p("full"), p("fifo"), p("lonely-fifo")
    try:
        os.mknod(null, 0o666 | stat.S_IFCHR, os.makedev(1, 3))
        os.mknod(full, 0o666 | stat.S_IFCHR, os.makedev(1, 7))
    except PermissionError:
        print("note: mknod needs root: the device-node cases are skipped", file=sys.stderr)
        return
    os.mkfifo(fifo)
    os.mkfifo(lonely)
    vol, scv, render = p("v_96x80x70_uint8.raw"), p("v.scv"), ["--size", "32x32", "--tf", "ramp:60:255"]
    for name, argv in {"render -o null --stats null": ["render", vol, "-o", null, "--stats", null] + render,
                       "synth -o null": ["synth", "--dims", "32x32x32", "-o", null],
                       "convert -o null": ["convert", vol, "-o", null],
                       "export raw -o null": ["export", scv, "-o", null],
                       "export ome-zarr -o null": ["export", scv, "-o", null, "--format", "ome-zarr", "--force"],
                       "bench --json null": ["bench", vol, "--size", "16x16", "--frames", "1", "--json", null],
                       "stream --json null": ["stream", scv, "--views", "2", "--tf-changes", "1", "--frames", "4",
                                              "--json", null] + render,
                       "render --stats full": ["render", vol, "--stats", full] + render,
                       "render -o full": ["render", vol, "-o", full] + render,
                       "synth -o full": ["synth", "--dims", "32x32x32", "-o", full],
                       "render -o - --stats -": ["render", vol, "-o", "-", "--stats", "-"] + render,
                       "render -o fifo (read)": ["render", vol, "-o", fifo] + render,
                       "render -o fifo (no reader)": ["render", vol, "-o", lonely] + render,
                       "convert -o fifo": ["convert", vol, "-o", fifo]}.items():
        cases.append(("output nodes", name, argv))
    # The FIFO's reader, waiting in open() until the render opens the other end (once).
    reader = subprocess.Popen(["sh", "-c", "cat '%s' > '%s'" % (fifo, p("fifo.png"))])
    is_char = lambda path, minor: (lambda: stat.S_ISCHR(os.lstat(path).st_mode) and os.lstat(path).st_rdev == os.makedev(1, minor))
    checks.append(("null stays a character device", is_char(null, 3)))
    checks.append(("full stays a character device", is_char(full, 7)))
    checks.append(("the FIFOs stay FIFOs", lambda: all(stat.S_ISFIFO(os.lstat(f).st_mode) for f in (fifo, lonely))))
    checks.append(("the FIFO's reader got a PNG", lambda: reader.wait(5) == 0 and
                   open(p("fifo.png"), "rb").read(8) == b"\x89PNG\r\n\x1a\n"))


def huge_count_cases(exe, w, cases, checks):
    """Counts far beyond their stated maximum (100,000 frames and views, 1,000,000 batches), slices
    that are not finite, viewer values that make no sense: refused by name before any work."""
    p = lambda n: os.path.join(w, n)
    vol, scv, render = p("v_96x80x70_uint8.raw"), p("v.scv"), ["--size", "32x32", "--tf", "ramp:60:255"]
    with open(p("sweep.json"), "w") as f:
        f.write('{"volume": {"path": "v_96x80x70_uint8.raw"}, "image": {"size": [32, 32]}}')
    with open(p("resize.json"), "w") as f:
        f.write('[{"type": "resize", "size": [4096, 4096]}]')
    for name, argv in {"render --frames 100001": ["render", vol, "--frames", "100001"] + render,
                       "render --frames 4294967295": ["render", vol, "--frames", "4294967295"] + render,
                       "render --frames 4294967296": ["render", vol, "--frames", "4294967296"] + render,
                       "render --progressive 1000001": ["render", scv, "--progressive", "1000001"] + render,
                       "bench --frames 4294967295": ["bench", vol, "--frames", "4294967295", "--size", "16x16"],
                       "sweep --frames 100001": ["sweep", p("sweep.json"), "-o", p("sw"), "--frames", "100001"],
                       "sweep --rounds x --frames": ["sweep", p("sweep.json"), "-o", p("sw"), "--frames", "1000",
                                                     "--rounds", "1000"],
                       "stream --frames 100001": ["stream", scv, "--frames", "100001"] + render,
                       "stream --views 4294967295": ["stream", scv, "--views", "4294967295", "--frames", "4294967295"] + render,
                       "stream --slice-ms inf": ["stream", scv, "--slice-ms", "inf"] + render,
                       "stream --slice-ms nan": ["stream", scv, "--slice-ms", "nan"] + render,
                       "stream --slice-ms 1e308": ["stream", scv, "--slice-ms", "1e308"] + render,
                       "view --exit-after nan": ["view", scv, "--exit-after", "nan"],
                       "view --exit-after inf": ["view", scv, "--exit-after", "inf"],
                       "view --window 4096x4096": ["view", scv, "--window", "4096x4096"],
                       "view resize 4096x4096": ["view", scv, "--replay", p("resize.json")]}.items():
        cases.append(("huge counts", name, argv))


def same_file_cases(exe, w, cases, checks):
    """An input that is also the output (the same path, a hard link, a symlink, an output directory
    holding the input): refused with --force or without, the input left as it was."""
    p = lambda n: os.path.join(w, n)
    shutil.copy(p("v.scv"), p("same.scv"))
    shutil.copy(p("v_96x80x70_uint8.raw"), p("same_96x80x70_uint8.raw"))
    os.link(p("same.scv"), p("hard.scv"))
    os.symlink(p("same_96x80x70_uint8.raw"), p("link_96x80x70_uint8.raw"))
    os.makedirs(p("holds.zarr"), exist_ok=True)
    shutil.copy(p("v.scv"), p("holds.zarr/in.scv"))
    raw, scv = p("same_96x80x70_uint8.raw"), p("same.scv")
    before = {f: open(f, "rb").read() for f in (raw, scv, p("holds.zarr/in.scv"))}
    for name, argv in {"export X -o X --force": ["export", scv, "-o", scv, "--force"],
                       "export X -o X": ["export", scv, "-o", scv],
                       "export X -o hard link": ["export", scv, "-o", p("hard.scv"), "--force"],
                       "export into a store holding it": ["export", p("holds.zarr/in.scv"), "-o", p("holds.zarr"), "--force"],
                       "convert X -o its symlink": ["convert", p("link_96x80x70_uint8.raw"), "-o", raw, "--force"],
                       "render --stats X": ["render", raw, "--size", "16x16", "--stats", raw],
                       "render -o its symlink": ["render", raw, "--size", "16x16", "-o", p("link_96x80x70_uint8.raw")],
                       "stream --json X": ["stream", scv, "--views", "2", "--tf-changes", "1", "--frames", "4",
                                           "--json", scv]}.items():
        cases.append(("same file", name, argv))
    checks.append(("same-file inputs unchanged", lambda: all(open(f, "rb").read() == b for f, b in before.items())))


def non_utf8_cases(exe, w, cases, checks):
    """Text that is not UTF-8 where it would go into JSON: refused by its option's name (or, for a
    file name written into a stats file, replaced by U+FFFD)."""
    p = lambda n: os.path.join(w, n)
    odd = os.fsencode(p("odd")) + b"\xff_96x80x70_uint8.raw"
    shutil.copy(p("v_96x80x70_uint8.raw"), odd)
    for name, argv in {"export --name \\xff\\xfe": ["export", p("v.scv"), "-o", p("n.zarr"), "--name", b"\xff\xfe"],
                       "export --name a\\xc3": ["export", p("v.scv"), "-o", p("n.zarr"), "--name", b"a\xc3"],
                       "bench --label \\xff": ["bench", p("v_96x80x70_uint8.raw"), "--size", "16x16", "--frames", "1",
                                               "--label", b"\xff"],
                       "render --stats of \\xff.raw": ["render", odd, "--size", "16x16", "--stats", p("odd.json")],
                       "convert \\xff.raw": ["convert", odd, "-o", p("odd.scv"), "--force"]}.items():
        cases.append(("non-UTF-8 text", name, argv))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--exe", default="build/sparsecast")
    ap.add_argument("--flips", type=int, default=None)
    ap.add_argument("--short", action="store_true", help="10 flips and a few cases of each input family")
    args = ap.parse_args()
    exe = os.path.abspath(args.exe)
    flips = args.flips if args.flips is not None else (10 if args.short else 200)
    w = tempfile.mkdtemp(prefix="sparsecast-hostile-")
    try:
        return sweep(exe, w, flips, args.short)
    finally:
        shutil.rmtree(w, ignore_errors=True)


def sweep(exe, w, flips, short=False):
    def path(name):
        return os.path.join(w, name)

    def write(name, data):
        with open(path(name), "wb" if isinstance(data, bytes) else "w") as f:
            f.write(data)
        return path(name)

    subprocess.run([exe, "synth", "-o", path("v_96x80x70_uint8.raw"), "--shape", "shells", "--dims", "96x80x70"],
                   check=True, stdout=subprocess.DEVNULL)
    subprocess.run([exe, "convert", path("v_96x80x70_uint8.raw"), "-o", path("v.scv")], check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    good = open(path("v.scv"), "rb").read()
    render = ["--size", "32x32", "--tf", "ramp:60:255"]
    cases = []  # (family, name, argv)

    def scv_case(name, data):
        f = write(name + ".scv", data)
        for cmd in (["info", f], ["export", f, "-o", path(name + ".raw"), "--force"],
                    ["render", f, "-o", path(name + ".png")] + render):
            cases.append(("scv forged", name + " " + cmd[0], cmd))

    s = Scv(good); struct.pack_into("<III", s.b, 20, 0xFFFFFFFF, 1, 1); struct.pack_into("<I", s.b, 48, 2)
    scv_case("dims4294967295", s.fix())
    s = Scv(good); struct.pack_into("<QI", s.b, s.brick_entry(0, 0), 2**64 - 16, 64); scv_case("brick-wrap", s.fix())
    s = Scv(good); struct.pack_into("<Q", s.b, s.summary_entry(0, 1), 2**64 - 4); scv_case("summary-wrap", s.fix())
    s = Scv(good); struct.pack_into("<Q", s.b, s.level(0) + 40, 2**64 - 32); scv_case("index-wrap", s.fix())
    s = Scv(good); struct.pack_into("<d", s.b, 64, -1.0); scv_case("negative-spacing", s.fix())
    s = Scv(good); struct.pack_into("<dd", s.b, 104, 10.0, 5.0); scv_case("min-over-max", s.fix())
    s = Scv(good); struct.pack_into("<H", s.b, 8, 3); scv_case("version3", s.fix())
    s = Scv(good); struct.pack_into("<I", s.b, s.brick_entry(1, 0) + 8, 0x7FFFFFFF); scv_case("brick-size", s.fix())
    s = Scv(good); struct.pack_into("<Id", s.b, s.brick_entry(0, 0) + 8, 0, 1e10); scv_case("empty-brick-1e10", s.fix())
    deep = b"[" * 100000 + b"]" * 100000
    s = Scv(good + deep); tail = 16 + 72 * s.levels
    struct.pack_into("<QQ", s.b, s.dir_off + tail, len(good), len(deep)); scv_case("metadata-deep", s.fix())
    rng = random.Random(16)
    for k in range(flips):
        b = bytearray(good)
        for _ in range(rng.randint(1, 4)):
            b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
        f = write("flip%d.scv" % k, bytes(b))
        cases.append(("scv flips", "flip%d" % k, ["render", f, "-o", path("f.png")] + render))
    for k in range(5 if short else 20):
        f = write("trunc%d.scv" % k, good[:rng.randrange(len(good))])
        cases.append(("scv truncated", "trunc%d" % k, ["info", f]))

    data64 = bytes(64)
    nrrd = {
        "sizes-wrap": b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 1073741824 1073741824 1073741824\nencoding: raw\n\n" + data64,
        "gzip-65536^3": b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 65536 65536 65536\nencoding: gzip\n\n" + gzip.compress(data64),
        "no-blank-line": b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 4 4 4\nencoding: raw\nbyte skip: 1\n" + data64,
        "endian-middle": b"NRRD0004\ntype: ushort\ndimension: 3\nsizes: 2 2 2\nencoding: raw\nendian: middle\n\n" + data64,
        "not-gzip": b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 4 4 4\nencoding: gzip\n\n" + data64,
        "line-skip-beyond": b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 2 2\nencoding: raw\nline skip: 5\nbyte skip: 2\n\n" + data64,
        "bad-sizes": b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 10 abc 3\nencoding: raw\n\n" + data64,
    }
    write("tiny.raw", bytes(8))
    nrrd["huge-line-skip"] = b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 2 2\nencoding: raw\ndata file: tiny.raw\nline skip: 9223372036854775807\n"
    nrrd["dev-zero"] = b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 2 2\nencoding: raw\ndata file: /dev/zero\n"
    os.makedirs(path("adir"), exist_ok=True)
    nrrd["data-dir"] = b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 2 2\nencoding: raw\ndata file: adir\n"
    for name, text in nrrd.items():
        f = write(name + ".nrrd", text)
        cases.append(("nrrd", name, ["convert", f, "-o", path(name + ".scv"), "--force"]))
    empty = write("empty.raw", b"")
    cases.append(("raw", "dims-wrap", ["convert", empty, "--dims", "4194304x2097152x2097152", "--type", "uint8",
                                       "-o", path("e.scv"), "--force"]))
    cases.append(("raw", "dims-wrap render", ["render", empty, "--dims", "4194304x2097152x2097152", "--type", "uint8",
                                              "-o", path("e.png")]))
    cases.append(("raw", "directory", ["convert", path("adir") + "/", "--dims", "2x2x2", "--type", "uint8", "-o", path("d.scv")]))
    cases.append(("tiff", "width-4294967295", ["convert", write("wide.tif", tiff_header(0xFFFFFFFF, 1, 0xFFFFFFFF)),
                                               "-o", path("w.scv"), "--force"]))
    os.makedirs(path("stack"), exist_ok=True)
    cases.append(("tiff", "empty-stack-dir", ["convert", path("stack"), "-o", path("st.scv"), "--force"]))

    vol = path("v_96x80x70_uint8.raw")
    d2 = write("d2.json", b'{"rows": [{"gradient": 0, "points": ' + deep + b"}]}")
    cases.append(("json", "tf2d-deep", ["render", vol, "-o", path("j.png"), "--tf2d", d2, "--size", "32x32"]))
    cases.append(("json", "tf-deep", ["render", vol, "-o", path("j.png"), "--tf", write("d1.json", b'{"points": ' + deep + b"}")]))
    cases.append(("json", "scene-tf-deep", ["render", "--scene", write("s1.json", b'{"volume": {"path": "v_96x80x70_uint8.raw"}, '
                                                                       b'"transfer_function": {"points": ' + deep + b"}}"), "-o", path("j.png")]))
    cases.append(("json", "scene-1e400", ["render", "--scene", write("s2.json", '{"volume": {"path": "v_96x80x70_uint8.raw"}, '
                                                                     '"camera": {"fov": 1e400}}'), "-o", path("j.png")]))
    cases.append(("json", "scene-is-dir", ["render", "--scene", path("adir"), "-o", path("j.png")]))
    scv = path("v.scv")
    for name, extra in {"progressive-1e6": ["--progressive", "1000000"], "budget-0.5": ["--budget", "0.5"],
                        "ramp-1e308": ["--tf", "ramp:-1e308:1e308"], "spacing-1e308": ["--spacing", "1e308,1e308,1e308"],
                        "range-1e308": ["--range", "-1e308:1e308"], "size-0x0": ["--size", "0x0"], "fov-0": ["--fov", "0"],
                        "eye-nan": ["--eye", "nan,0,0"], "budget-16K": ["--budget", "16K"]}.items():
        cases.append(("options", name, ["render", scv, "-o", path("o.png"), "--size", "32x32"] + extra))
    cases.append(("outputs", "output-is-dir", ["convert", vol, "-o", path("adir"), "--force"]))
    cases += tiff_truncation_cases(exe, w, short)
    cases += tiff_long_piece_cases(exe, w, short)
    cases += nifti_scaling_cases(exe, w)
    cases += symlink_loop_cases(w)
    checks = []  # (name, check) run after the cases: what a case must have left alone
    output_node_cases(exe, w, cases, checks)
    huge_count_cases(exe, w, cases, checks)
    same_file_cases(exe, w, cases, checks)
    non_utf8_cases(exe, w, cases, checks)

    bad = 0
    families = {}
    print("| family | case | exit | s | peak MiB | stderr lines | verdict |")
    print("|---|---|---|---|---|---|---|")
    for family, name, argv, *check in cases:
        rc, err, wall, peak = run(exe, argv, w)
        lines = [l for l in err.splitlines() if l.strip()]
        errors = [l for l in lines if "error" in l]
        ok = (rc is not None and wall <= LIMIT_S and peak <= LIMIT_MIB and
              (rc == 0 or (rc in (1, 2) and len(errors) == 1 and "internal error" not in errors[0])))
        problem = check[0](rc, err) if ok and check else None  # a case's own check (see input_check)
        if problem:
            ok, err = False, problem
        bad += not ok
        f = families.setdefault(family, [0, 0, 0.0, 0.0])
        f[0] += 1; f[1] += ok; f[2] = max(f[2], wall); f[3] = max(f[3], peak)
        if family not in ("scv flips", "scv truncated") or not ok:
            print("| %s | %s | %s | %.2f | %.0f | %d | %s |" % (family, name, "timeout" if rc is None else rc, wall, peak,
                  len(lines), "ok" if ok else "BROKEN: " + err[-200:].replace("\n", " ")))
    print("\n| family | cases | ok | slowest s | largest peak MiB |\n|---|---|---|---|---|")
    for family, (n, ok, slowest, peak) in families.items():
        print("| %s | %d | %d | %.2f | %.0f |" % (family, n, ok, slowest, peak))
    for name, check in checks:
        try:
            intact = bool(check())
        except Exception as e:  # a node that is gone, a reader that never ended
            intact = False
            name += " (%s)" % e
        bad += not intact
        print("after the cases: %s: %s" % (name, "ok" if intact else "BROKEN"))
    print("\n%d passed, %d failed" % (len(cases) + len(checks) - bad, bad))
    return 1 if bad else 0


# ---- Input families of issue 27 (TIFF truncation and long strips against tifffile, NIfTI
# scaling and dim[4] against nibabel, symlink loops). Each returns cases of (family, name, argv,
# check): check(rc, stderr) gives None or what is wrong beyond the one-line rule.

def have(*modules):
    try:
        for m in modules:
            __import__(m)
        return True
    except ImportError:
        print("skipped: python cannot import %s (tools/setup.sh installs it)" % ", ".join(modules))
        return False


def exported(exe, scv, cwd):
    """The voxels of `scv` (level 0) as bytes, by `sparsecast export`; None if that fails."""
    raw = scv + ".raw"
    r = subprocess.run([exe, "export", scv, "-o", raw, "--force"], cwd=cwd, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL)
    return open(raw, "rb").read() if r.returncode == 0 else None


def input_check(exe, w, scv, expected, must_fail=False, names=None):
    """A check: a failure must be expected (or allowed), and a success must have written `scv`
    whose voxels equal expected() (bytes, x fastest); `names` must appear in a failure's line."""
    def check(rc, err):
        if rc != 0:
            if names and names not in err:
                return "the error does not name %s: %s" % (names, err.strip())
            return None
        if must_fail:
            return "exit 0, expected an error"
        want = expected()
        got = exported(exe, scv, w)
        if want is None:
            return "exit 0 where the reference reader fails"
        return None if got == want else "exit 0 but the voxels differ from the reference reader's"
    return check


def tiff_truncation_cases(exe, w, short):
    """5-page tifffile stacks (classic, BigTIFF) cut short: an error naming the page, or with
    --allow-truncated the pages before the cut, equal to what tifffile reads of them."""
    if not have("tifffile", "numpy"):
        return []
    import numpy as np, tifffile
    arr = np.random.default_rng(27).integers(0, 256, size=(5, 20, 24), dtype=np.uint8)
    cases = []
    for big in (False, True):
        name = "t5%s.tif" % ("-big" if big else "")
        tifffile.imwrite(os.path.join(w, name), arr, bigtiff=big, photometric="minisblack", metadata=None)
        data = open(os.path.join(w, name), "rb").read()
        for percent in ((50,) if short else (30, 50, 75, 95)):
            cut = os.path.join(w, "cut%d-%s" % (percent, name))
            open(cut, "wb").write(data[:len(data) * percent // 100])
            scv = cut + ".scv"

            def reference(cut=cut, scv=scv):
                # The pages we kept must be tifffile's first pages, exactly.
                n = struct.unpack_from("<I", open(scv, "rb").read(), 28)[0]  # dims[2] of the .scv header
                try:
                    with tifffile.TiffFile(cut) as t:
                        return b"".join(t.pages[i].asarray().tobytes() for i in range(n))
                except Exception:
                    return None
            cases.append(("tiff truncated", "%d%% %s" % (percent, name), ["convert", cut, "-o", scv, "--force"],
                          input_check(exe, w, scv, None, must_fail=True, names=cut)))
            cases.append(("tiff truncated", "%d%% %s allowed" % (percent, name),
                          ["convert", cut, "-o", scv, "--force", "--allow-truncated"], input_check(exe, w, scv, reference)))
    pages = bytearray(open(os.path.join(w, "t5.tif"), "rb").read())
    at = struct.unpack_from("<I", pages, 4)[0]
    first = at
    while True:  # to the last IFD, then back to the first: a loop
        n = struct.unpack_from("<H", pages, at)[0]
        nxt = struct.unpack_from("<I", pages, at + 2 + 12 * n)[0]
        if nxt == 0:
            break
        at = nxt
    struct.pack_into("<I", pages, at + 2 + 12 * n, first)
    loop = os.path.join(w, "loop.tif")
    open(loop, "wb").write(bytes(pages))
    cases.append(("tiff ifd loop", "last-to-first", ["convert", loop, "-o", loop + ".scv", "--force"],
                  input_check(exe, w, loop + ".scv", None, must_fail=True, names=loop)))
    return cases


def crafted_tiff(path, width, height, compression, rows, tiled, pieces):
    """A classic TIFF of one uint8 page whose strips (or rows x rows tiles) are `pieces`, as stored."""
    b = bytearray(b"II*\x00\x00\x00\x00\x00")
    offsets, counts = [], []
    for p in pieces:
        offsets.append(len(b)); counts.append(len(p)); b += p
    def array(v):
        if len(v) == 1:
            return v[0]
        at = len(b)
        for x in v:
            b.extend(struct.pack("<I", x))
        return at
    off_at, cnt_at = array(offsets), array(counts)
    n = len(pieces)
    e = [(256, 4, 1, width), (257, 4, 1, height), (258, 3, 1, 8), (259, 3, 1, compression), (262, 3, 1, 1)]
    if tiled:
        e += [(277, 3, 1, 1), (322, 4, 1, rows), (323, 4, 1, rows), (324, 4, n, off_at), (325, 4, n, cnt_at)]
    else:
        e += [(273, 4, n, off_at), (277, 3, 1, 1), (278, 4, 1, rows), (279, 4, n, cnt_at)]
    if len(b) % 2:
        b.append(0)
    struct.pack_into("<I", b, 4, len(b))
    b += struct.pack("<H", len(e))
    for tag, typ, count, value in e:
        b += struct.pack("<HHII", tag, typ, count, value) if typ == 4 else struct.pack("<HHIHH", tag, typ, count, value, 0)
    b += struct.pack("<I", 0)
    open(path, "wb").write(bytes(b))


def tiff_long_piece_cases(exe, w, short):
    """Deflate strips and tiles whose streams decode past their size: the converted voxels must
    equal tifffile's, or the run must fail with one line."""
    if not have("tifffile", "numpy"):
        return []
    import numpy as np, tifffile
    page = np.random.default_rng(28).integers(0, 256, size=(20, 24), dtype=np.uint8)
    raw = page.tobytes()
    cases = []

    def reference(path):
        def read():
            try:
                return tifffile.imread(path).astype(np.uint8).tobytes()
            except Exception:
                return None
        return read
    extras = (1, 120) if short else (1, 120, 1080)
    for extra in extras:  # four strips of 5 rows, strip 1 long
        pieces = [zlib.compress(raw[120 * k:120 * k + 120] + (bytes([90]) * extra if k == 1 else b"")) for k in range(4)]
        f = os.path.join(w, "long-strip-%d.tif" % extra)
        crafted_tiff(f, 24, 20, 8, 5, False, pieces)
        cases.append(("tiff long strips", "strip 1 +%d bytes" % extra, ["convert", f, "-o", f + ".scv", "--force"],
                      input_check(exe, w, f + ".scv", reference(f))))
    f = os.path.join(w, "long-single.tif")
    crafted_tiff(f, 24, 20, 8, 20, False, [zlib.compress(raw + raw)])
    cases.append(("tiff long strips", "one strip 2x", ["convert", f, "-o", f + ".scv", "--force"],
                  input_check(exe, w, f + ".scv", reference(f))))
    tiles = np.random.default_rng(29).integers(0, 256, size=(32, 32), dtype=np.uint8)
    pieces = []
    for k in range(4):
        t = tiles[16 * (k // 2):16 * (k // 2) + 16, 16 * (k % 2):16 * (k % 2) + 16].tobytes()
        pieces.append(zlib.compress(t * (10 if k == 2 else 1)))
    f = os.path.join(w, "long-tile.tif")
    crafted_tiff(f, 32, 32, 8, 16, True, pieces)
    cases.append(("tiff long strips", "tile 2 10x", ["convert", f, "-o", f + ".scv", "--force"],
                  input_check(exe, w, f + ".scv", reference(f))))
    return cases


def nifti_scaling_cases(exe, w):
    """NIfTI scl_slope that overflows float32, and a dim[4] far beyond the file: errors."""
    if not have("nibabel", "numpy"):
        return []
    import numpy as np, nibabel as nib
    arr = np.random.default_rng(30).integers(-3000, 3000, size=(7, 6, 5), dtype=np.int16)
    base = os.path.join(w, "n-base.nii")
    nib.save(nib.Nifti1Image(arr, np.eye(4)), base)
    data = open(base, "rb").read()
    cases = []
    for name, fields in (("slope-3e38", [(112, "<f", 3e38)]), ("slope-1e38-inter-3e38", [(112, "<f", 1e38), (116, "<f", 3e38)]),
                         ("dim4-30000", [(40, "<h", 4), (48, "<h", 30000)])):
        b = bytearray(data)
        for off, fmt, v in fields:
            struct.pack_into(fmt, b, off, v)
        for ext, blob in ((".nii", bytes(b)), (".nii.gz", gzip.compress(bytes(b)))):
            f = os.path.join(w, name + ext)
            open(f, "wb").write(blob)
            cases.append(("nifti scaling/dim4", name + ext, ["convert", f, "-o", f + ".scv", "--force"],
                          input_check(exe, w, f + ".scv", None, must_fail=True, names=f)))
    return cases


def symlink_loop_cases(w):
    """Links to themselves where readers touch the file system: one line naming the path."""
    cases = []
    d = os.path.join(w, "loops")
    os.makedirs(os.path.join(d, "stack"))
    os.makedirs(os.path.join(d, "arr.zarr"))
    open(os.path.join(d, "stack", "z0.tif"), "wb").write(tiff_header(4, 4, 16))
    for link in ("loop.tif", "stack/z1.tif", "arr.zarr/.zarray", "l_2x2x2_uint8.raw"):
        os.symlink(os.path.basename(link), os.path.join(d, link))
    def named(p):
        return lambda rc, err: None if rc != 0 and p in err else "expected an error naming %s: %s" % (p, err.strip())
    for name, inp, p in (("tiff file", "loop.tif", "loop.tif"), ("tiff slice", "stack", "stack/z1.tif"),
                         ("zarr .zarray", "arr.zarr", "arr.zarr/.zarray"), ("raw", "l_2x2x2_uint8.raw", "l_2x2x2_uint8.raw")):
        cases.append(("symlink loops", name, ["convert", os.path.join(d, inp), "-o", os.path.join(d, "o.scv"), "--force"],
                      named(os.path.join(d, p))))
    return cases


if __name__ == "__main__":
    sys.exit(main())
