// NIfTI-1/2 input and NRRD `space origin`, end to end: fixtures written by nibabel (the reference
// reader), converted by `sparsecast convert`, read back by `export` and `info --json`, compared
// with nibabel's own array byte for byte. Hostile headers each end in one line naming the file.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "cli_runner.hpp"
#include "python_fixture.hpp"
#include "test_helpers.hpp"

namespace {

using sparsecast::test_support::slurp;

// The fixture writer: `make.py CASE DIR` writes DIR/CASE.nii[.gz] with nibabel, and (for the
// valid cases) DIR/CASE.expected.raw (nibabel's array, x fastest) and DIR/CASE.expected.json.
// Hostile cases start from a valid file and patch header fields with struct.
const char* kFixtures = R"PY(
import gzip, json, struct, sys
import numpy as np
import nibabel as nib
case, d = sys.argv[1], sys.argv[2]
rng = np.random.default_rng(7)
def expect(name, img, arr, ext):
    p = f"{d}/{name}.{ext}"
    nib.save(img, p)
    back = nib.load(p)
    a = np.asanyarray(back.dataobj) if arr is None else arr
    a = a.astype(a.dtype.newbyteorder("<"))  # a raw file is little-endian
    open(f"{d}/{name}.expected.raw", "wb").write(a.tobytes(order="F"))
    z = [abs(float(v)) or 1.0 for v in back.header["pixdim"][1:4]]  # a 2D file's pixdim[3] too
    json.dump({"spacing": z,
               "origin": [float(v) for v in back.affine[:3, 3]]}, open(f"{d}/{name}.expected.json", "w"))
    return p
def patch(src, dst, fields):  # fields: (offset, struct format, value)
    b = bytearray(open(src, "rb").read())
    for off, fmt, v in fields: struct.pack_into(fmt, b, off, v)
    open(dst, "wb").write(bytes(b))
aff = np.diag([0.5, 0.75, 2.0, 1.0]); aff[:3, 3] = [-3.0, 4.5, 10.0]
if case == "u16gz":
    arr = rng.integers(0, 65536, size=(13, 11, 7), dtype=np.uint16)
    img = nib.Nifti1Image(arr, aff); img.header.set_xyzt_units("mm")
    expect(case, img, None, "nii.gz")
elif case == "f32v2":
    arr = rng.normal(size=(9, 8, 5)).astype(np.float32)
    expect(case, nib.Nifti2Image(arr, aff), None, "nii")
elif case == "scaled":
    arr = rng.integers(-3000, 3000, size=(10, 6, 4), dtype=np.int16)
    nib.save(nib.Nifti1Image(arr, aff), f"{d}/plain.nii")
    patch(f"{d}/plain.nii", f"{d}/{case}.nii", [(112, "<f", 2.0), (116, "<f", -10.0)])
    back = nib.load(f"{d}/{case}.nii")
    assert back.dataobj.slope == 2.0 and back.dataobj.inter == -10.0
    open(f"{d}/{case}.expected.raw", "wb").write(back.get_fdata().astype(np.float32).tobytes(order="F"))
    json.dump({"spacing": [0.5, 0.75, 2.0], "origin": [-3.0, 4.5, 10.0]}, open(f"{d}/{case}.expected.json", "w"))
elif case == "bigendian":
    arr = rng.integers(-32768, 32768, size=(7, 9, 6), dtype=np.int16)
    img = nib.Nifti1Image(arr.astype(">i2"), aff, nib.Nifti1Header(endianness=">"))
    img.set_data_dtype(">i2")
    p = expect(case, img, None, "nii")
    assert open(p, "rb").read(4) == struct.pack(">i", 348) and nib.load(p).get_data_dtype() == np.dtype(">i2")
elif case == "f64gz":
    arr = rng.normal(size=(5, 6, 7)) * 1000
    expect(case, nib.Nifti1Image(arr, aff), arr.astype(np.float32), "nii.gz")
elif case == "4d":
    arr = rng.integers(0, 256, size=(6, 5, 4, 3), dtype=np.uint8)
    expect(case, nib.Nifti1Image(arr, aff), arr[..., 2], "nii")
elif case.startswith("type_"):  # type_<numpy dtype>: a 2D (dim[0] = 2) slice of every value range
    t = np.dtype(case[5:])
    lo, hi = (-1000.0, 1000.0) if t.kind == "f" else (max(np.iinfo(t).min, -2**24), min(np.iinfo(t).max, 2**24))
    arr = rng.uniform(lo, hi, size=(17, 5)).astype(t)
    arr.flat[:2] = [lo, hi]
    stored = {"int8": "int16", "uint32": "float32", "int32": "float32", "float64": "float32"}.get(t.name, t.name)
    expect(case, nib.Nifti1Image(arr, aff), arr.astype(stored), "nii")
elif case == "chris":
    src = sys.argv[3]
    meta = json.load(open(src + "/meta.json"))
    r = meta["raw"]; x, y, z = r["dims_xyz"]
    vox = np.fromfile(src + "/" + r["file"], dtype=np.uint8).reshape(z, y, x).transpose(2, 1, 0)
    img = nib.Nifti1Image(vox, np.array(meta["nifti_affine"])); img.header.set_xyzt_units("mm")
    nib.save(img, f"{d}/{case}.nii.gz")
else:  # hostile: patches of a valid little-endian NIfTI-1 (or -2) file
    arr = rng.integers(0, 65536, size=(13, 11, 7), dtype=np.uint16)
    nib.save(nib.Nifti1Image(arr, aff), f"{d}/base.nii")
    nib.save(nib.Nifti2Image(arr, aff), f"{d}/base2.nii")
    base = open(f"{d}/base.nii", "rb").read()
    out = f"{d}/{case}"
    if case == "header.nii": open(out, "wb").write(base[:200])
    elif case == "data.nii": open(out, "wb").write(base[:-10])
    elif case == "data.nii.gz": open(out, "wb").write(gzip.compress(base[:-10]))
    elif case == "cut.nii.gz": c = gzip.compress(base); open(out, "wb").write(c[: len(c) // 2])
    elif case == "offset.nii": patch(f"{d}/base.nii", out, [(108, "<f", 1e6)])
    elif case == "huge.nii": patch(f"{d}/base2.nii", out, [(24, "<q", 2**31), (32, "<q", 2**31), (40, "<q", 2**31)])
    elif case == "negative.nii": patch(f"{d}/base.nii", out, [(44, "<h", -5)])
    elif case == "rgb.nii": patch(f"{d}/base.nii", out, [(70, "<h", 128), (72, "<h", 24)])
    elif case == "nanpixdim.nii": patch(f"{d}/base.nii", out, [(84, "<f", float("nan"))])
    elif case == "overflow.nii": patch(f"{d}/base.nii", out, [(112, "<f", 3e38)])  # nibabel: finite float64
    elif case == "dim4.nii": patch(f"{d}/base.nii", out, [(40, "<h", 4), (48, "<h", 30000)])
    elif case == "dim4.nii.gz": patch(f"{d}/base.nii", f"{d}/p.nii", [(40, "<h", 4), (48, "<h", 30000)]); open(out, "wb").write(gzip.compress(open(f"{d}/p.nii", "rb").read()))
    else: sys.exit("unknown case " + case)
)PY";

using Result = sparsecast::test_support::CommandResult;

class Nifti : public ::testing::Test {
 protected:
  void SetUp() override {
    if (const std::string why = sparsecast::test_support::python_missing({"nibabel", "numpy"}); !why.empty())
      GTEST_SKIP() << why << ": the NIfTI fixtures are written with nibabel";
    std::ofstream(dir_.file("make.py")) << kFixtures;
  }
  Result run(const std::string& args) {
    return sparsecast::test_support::run_shell(std::string(SPARSECAST_EXE) + " " + args, dir_.path());
  }
  // Writes fixture `name` (see make.py); fails the test if the writer fails.
  void make(const std::string& name, const std::string& extra = "") {
    const std::string cmd = "/usr/bin/python3 " + dir_.file("make.py") + " " + name + " " + dir_.path().string() +
                            " " + extra + " 2>" + dir_.file("py.err");
    ASSERT_EQ(std::system(cmd.c_str()), 0) << slurp(dir_.file("py.err"));
  }
  // Converts `input`, exports level 0; returns `info --json`. Expects both to succeed.
  nlohmann::json convert(const std::string& input, const std::string& options = "") {
    const std::string scv = dir_.file("out.scv");
    std::filesystem::remove(scv);
    const Result c = run("convert " + input + " -o " + scv + " " + options);
    EXPECT_EQ(c.exit_code, 0) << c.err;
    const Result e = run("export " + scv + " -o " + dir_.file("out.raw") + " --force");
    EXPECT_EQ(e.exit_code, 0) << e.err;
    const Result i = run("info --json " + scv);
    EXPECT_EQ(i.exit_code, 0) << i.err;
    return i.exit_code == 0 ? nlohmann::json::parse(i.out) : nlohmann::json();
  }
  // convert of `name` to the expected voxels, type, spacing and origin.
  nlohmann::json check(const std::string& name, const std::string& file, const std::string& type,
                       const std::string& options = "") {
    const nlohmann::json info = convert(dir_.file(file), options);
    const nlohmann::json want = nlohmann::json::parse(slurp(dir_.file(name + ".expected.json")));
    const std::string expected = slurp(dir_.file(name + ".expected.raw")), got = slurp(dir_.file("out.raw"));
    EXPECT_FALSE(expected.empty());
    EXPECT_EQ(got.size(), expected.size()) << name;
    EXPECT_TRUE(got == expected) << name << ": exported voxels differ from nibabel's";
    EXPECT_EQ(info.value("type", ""), type) << name;
    for (int a = 0; a < 3; ++a) {
      EXPECT_NEAR(info["spacing"][a].get<double>(), want["spacing"][a].get<double>(), 1e-6) << name << " axis " << a;
      // The file's translation is voxel 0's centre; the .scv origin is its corner.
      EXPECT_NEAR(info["origin"][a].get<double>(), want["origin"][a].get<double>() - 0.5 * want["spacing"][a].get<double>(),
                  1e-5)
          << name << " axis " << a;
    }
    return info;
  }
  std::string notes(const nlohmann::json& info) { return info["metadata"]["source_metadata"]["notes"].dump(); }
  sparsecast::test_support::TempDir dir_;
};

TEST_F(Nifti, Nifti1GzipUint16EqualsNibabelWithPixdimSpacing) {
  make("u16gz");
  const auto info = check("u16gz", "u16gz.nii.gz", "uint16");
  EXPECT_EQ(info["dims"], nlohmann::json({13, 11, 7}));
  EXPECT_EQ(info["spacing"], nlohmann::json({0.5, 0.75, 2.0}));
  EXPECT_EQ(info["metadata"]["source_metadata"]["format"], "NIfTI-1");
  EXPECT_NE(notes(info).find("in mm"), std::string::npos) << notes(info);
}

TEST_F(Nifti, Nifti2Float32) {
  make("f32v2");
  const auto info = check("f32v2", "f32v2.nii", "float32");
  EXPECT_EQ(info["metadata"]["source_metadata"]["format"], "NIfTI-2");
}

TEST_F(Nifti, SclSlopeAndInterApplyAsFloat32AndInfoSaysSo) {
  make("scaled");
  check("scaled", "scaled.nii", "float32");
  const Result r = run("info " + dir_.file("out.scv"));
  EXPECT_NE(r.out.find("scl_slope 2 and scl_inter -10 applied: int16 stored as float32"), std::string::npos) << r.out;
}

TEST_F(Nifti, BigEndianInt16AndFloat64Widening) {
  make("bigendian");
  const auto info = check("bigendian", "bigendian.nii", "int16");
  EXPECT_EQ(info["metadata"]["source_metadata"]["byte_order"], "big");
  make("f64gz");
  const auto f64 = check("f64gz", "f64gz.nii.gz", "float32");
  EXPECT_NE(notes(f64).find("float64 stored as float32"), std::string::npos) << notes(f64);
}

// Every supported type, as a 2D file (one slice): uint32/int32 within 2^24, so float32 is exact.
TEST_F(Nifti, EveryTypeOfA2DSliceEqualsNibabel) {
  const std::pair<const char*, const char*> types[] = {{"uint8", "uint8"},     {"int8", "int16"},
                                                       {"uint16", "uint16"},   {"int16", "int16"},
                                                       {"uint32", "float32"},  {"int32", "float32"},
                                                       {"float32", "float32"}, {"float64", "float32"}};
  for (const auto& [type, stored] : types) {
    const std::string name = std::string("type_") + type;
    make(name);
    const auto info = check(name, name + ".nii", stored);
    EXPECT_EQ(info["dims"], nlohmann::json({17, 5, 1})) << type;
    EXPECT_EQ(info["metadata"]["source_metadata"]["datatype"], type);
  }
}

TEST_F(Nifti, FourDimensionsPickATimepoint) {
  make("4d");
  check("4d", "4d.nii", "uint8", "--timepoint 2");
  // Without --timepoint: timepoint 0, and the notes say that there are others.
  const auto first = convert(dir_.file("4d.nii"));
  EXPECT_EQ(slurp(dir_.file("out.raw")).size(), 6u * 5 * 4);
  EXPECT_NE(slurp(dir_.file("out.raw")), slurp(dir_.file("4d.expected.raw")));
  EXPECT_NE(notes(first).find("timepoint 0 of 3"), std::string::npos) << notes(first);
  const Result r = run("convert " + dir_.file("4d.nii") + " -o " + dir_.file("t3.scv") + " --timepoint 3");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("3 timepoints"), std::string::npos) << r.err;
  const Result c = run("convert " + dir_.file("4d.nii") + " -o " + dir_.file("c.scv") + " --channel 0");
  EXPECT_NE(c.exit_code, 0);
  EXPECT_NE(c.err.find("--channel"), std::string::npos) << c.err;
  EXPECT_FALSE(std::filesystem::exists(dir_.file("t3.scv")) || std::filesystem::exists(dir_.file("c.scv")));
}

TEST_F(Nifti, SharedChrisT1MriThroughNibabelEqualsTheOriginalVoxels) {
  const std::string src = std::string(SPARSECAST_SHARED_DATA) + "/niivue_chris_t1_mri";
  const std::string raw = src + "/niivue_chris_t1_mri_188x256x190_uint8.raw";
  if (!std::filesystem::exists(raw)) GTEST_SKIP() << "shared data not found at " << raw;
  make("chris", src);
  const auto info = convert(dir_.file("chris.nii.gz"));
  EXPECT_EQ(info["dims"], nlohmann::json({188, 256, 190}));
  EXPECT_TRUE(slurp(dir_.file("out.raw")) == slurp(raw)) << "voxels differ from the shared raw";
  const nlohmann::json meta = nlohmann::json::parse(slurp(src + "/meta.json"));
  for (int a = 0; a < 3; ++a) {
    EXPECT_NEAR(info["spacing"][a].get<double>(), meta["spacing_xyz_mm"][a].get<double>(), 1e-6);
    EXPECT_NEAR(info["origin"][a].get<double>(),
                meta["nifti_affine"][a][3].get<double>() - 0.5 * meta["spacing_xyz_mm"][a].get<double>(), 1e-4);
  }
}

TEST_F(Nifti, HostileHeadersAndDataAreOneLineNamingTheFile) {
  const std::pair<const char*, const char*> cases[] = {
      {"header.nii", "truncated NIfTI-1 header"},
      {"data.nii", "is truncated"},
      {"data.nii.gz", "slice"},
      {"cut.nii.gz", "truncated"},
      {"offset.nii", "vox_offset 1000000 is beyond the end"},
      {"huge.nii", "too large"},
      {"negative.nii", "dim[2] = -5"},
      {"rgb.nii", "RGB24"},
      {"nanpixdim.nii", "pixdim[2]"},
      {"overflow.nii", "and scl_inter 0 scale the stored value"},
      {"dim4.nii", "its 30000 timepoints (dim[4]) need"},
      {"dim4.nii.gz", "is truncated"},
  };
  for (const auto& [name, words] : cases) {
    make(name);
    const std::string input = dir_.file(name), out = dir_.file("hostile.scv");
    const Result r = run("convert " + input + " -o " + out);
    EXPECT_TRUE(r.exit_code == 1 || r.exit_code == 2) << name << " -> " << r.exit_code << ": " << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << name << ": " << r.err;
    EXPECT_NE(r.err.find(input), std::string::npos) << name << ": the message does not name the file: " << r.err;
    EXPECT_NE(r.err.find(words), std::string::npos) << name << ": expected '" << words << "' in: " << r.err;
    EXPECT_EQ(r.err.find("internal error"), std::string::npos) << r.err;
    EXPECT_FALSE(std::filesystem::exists(out)) << name;
    for (const auto& e : std::filesystem::directory_iterator(dir_.path()))
      EXPECT_EQ(e.path().filename().string().find(".tmp-"), std::string::npos) << name << ": " << e.path();
  }
}

// NRRD `space origin`: kept as the .scv origin; malformed origins are refused. Needs no Python.
TEST(NrrdOrigin, SpaceOriginIsTheFileOrigin) {
  sparsecast::test_support::TempDir dir;
  const auto write = [&](const std::string& name, const std::string& origin) {
    std::ofstream(dir.file(name), std::ios::binary)
        << "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 3 4\nspace: left-posterior-superior\n"
        << "space directions: (0.5,0,0) (0,0.25,0) (0,0,2)\nspace origin: " << origin << "\nencoding: raw\n\n"
        << std::string(24, '\x07');
    return dir.file(name);
  };
  const auto sh = [&](const std::string& args) {
    return std::system((std::string(SPARSECAST_EXE) + " " + args + " >" + dir.file("o") + " 2>" + dir.file("e")).c_str());
  };
  ASSERT_EQ(sh("convert " + write("a.nrrd", "(1.5, -2,3.25)") + " -o " + dir.file("a.scv")), 0) << slurp(dir.file("e"));
  ASSERT_EQ(sh("info --json " + dir.file("a.scv")), 0);
  const auto info = nlohmann::json::parse(slurp(dir.file("o")));
  // (1.5,-2,3.25) is the first sample's centre; spacing (0.5, 0.25, 2): the corner is half a voxel before.
  EXPECT_EQ(info["origin"], nlohmann::json({1.25, -2.125, 2.25}));
  EXPECT_EQ(info["spacing"], nlohmann::json({0.5, 0.25, 2.0}));
  for (const char* bad : {"(1,nan,3)", "(1,2)", "(1,2,3,4)", "1,2,3", "(1,2x,3)", "(1,inf,3)"}) {
    EXPECT_NE(sh("convert " + write("b.nrrd", bad) + " -o " + dir.file("b.scv")), 0) << bad;
    const std::string err = slurp(dir.file("e"));
    EXPECT_NE(err.find("space origin"), std::string::npos) << bad << ": " << err;
    EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << err;
    EXPECT_FALSE(std::filesystem::exists(dir.file("b.scv"))) << bad;
  }
}

}  // namespace
