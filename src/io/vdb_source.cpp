// OpenVDB float grids: the volume is the active-voxel bounding box of the first float grid (or
// the one named), inactive voxels take the grid's background. Slices are filled from the tree's
// leaf nodes and active tiles that overlap them, so the grid is never densified as a whole.
#include <openvdb/openvdb.h>

#include <algorithm>
#include <cstring>

#include "util/error.hpp"
#include "io/slab_source.hpp"

namespace sparsecast {
namespace {

class VdbSource : public SlabSource {
 public:
  VdbSource(const std::string& path, const std::string& grid_name) : path_(path) {
    openvdb::initialize();
    try {
      openvdb::io::File file(path);
      file.open();
      openvdb::GridBase::Ptr base;
      for (auto it = file.beginName(); it != file.endName(); ++it) {
        if (!grid_name.empty() && it.gridName() != grid_name) continue;
        auto g = file.readGrid(it.gridName());
        if (g->isType<openvdb::FloatGrid>()) {
          base = g;
          name_ = it.gridName();
          break;
        }
      }
      file.close();
      if (!base) throw Error("'" + path + "' has no float grid" + (grid_name.empty() ? "" : " named '" + grid_name + "'"));
      grid_ = openvdb::gridPtrCast<openvdb::FloatGrid>(base);
    } catch (const openvdb::Exception& e) {
      throw Error("'" + path + "' is not a readable OpenVDB file (" + std::string(e.what()) + ")");
    }
    bbox_ = grid_->evalActiveVoxelBoundingBox();
    if (bbox_.empty()) throw Error("'" + path + "' grid '" + name_ + "' has no active voxels");
    const auto dim = bbox_.dim();
    for (int a = 0; a < 3; ++a) {
      if (dim[a] <= 0 || dim[a] > (1 << 30)) throw Error("'" + path + "' has an absurd active bounding box");
      info_.dims[a] = uint32_t(dim[a]);
    }
    info_.type = VoxelType::Float32;
    const auto voxel = grid_->voxelSize();
    info_.spacing = {voxel[0], voxel[1], voxel[2]};
  }

  const VolumeInfo& info() const override { return info_; }
  std::string description() const override {
    const auto& lo = bbox_.min();
    return "openvdb " + path_ + " grid '" + name_ + "' active bbox from (" + std::to_string(lo.x()) + ", " +
           std::to_string(lo.y()) + ", " + std::to_string(lo.z()) + ")";
  }

  void read_slices(uint32_t z, uint32_t count, uint8_t* dst) override {
    const size_t w = info_.dims[0], h = info_.dims[1];
    float* out = reinterpret_cast<float*>(dst);
    std::fill(out, out + w * h * count, grid_->background());
    const openvdb::Coord lo = bbox_.min();
    const int z0 = lo.z() + int(z), z1 = z0 + int(count) - 1;
    auto put = [&](const openvdb::Coord& c, float v) {
      if (c.z() < z0 || c.z() > z1) return;
      const size_t x = size_t(c.x() - lo.x()), y = size_t(c.y() - lo.y()), k = size_t(c.z() - z0);
      out[(k * h + y) * w + x] = v;
    };
    const auto& tree = grid_->tree();
    for (auto leaf = tree.cbeginLeaf(); leaf; ++leaf) {
      const openvdb::CoordBBox b = leaf->getNodeBoundingBox();
      if (b.max().z() < z0 || b.min().z() > z1) continue;
      for (auto v = leaf->cbeginValueOn(); v; ++v) put(v.getCoord(), *v);
    }
    // Active tiles above the leaf level cover whole boxes of voxels.
    auto tile = tree.cbeginValueOn();
    tile.setMaxDepth(openvdb::FloatTree::ValueOnCIter::LEAF_DEPTH - 1);
    for (; tile; ++tile) {
      openvdb::CoordBBox b;
      tile.getBoundingBox(b);
      if (b.max().z() < z0 || b.min().z() > z1) continue;
      b.intersect(bbox_);
      for (int kz = std::max(b.min().z(), z0); kz <= std::min(b.max().z(), z1); ++kz)
        for (int ky = b.min().y(); ky <= b.max().y(); ++ky)
          for (int kx = b.min().x(); kx <= b.max().x(); ++kx) put({kx, ky, kz}, *tile);
    }
  }

 private:
  std::string path_, name_;
  openvdb::FloatGrid::Ptr grid_;
  openvdb::CoordBBox bbox_;
  VolumeInfo info_;
};

}  // namespace

std::unique_ptr<SlabSource> open_vdb_source(const std::string& path, const std::string& grid) {
  return std::make_unique<VdbSource>(path, grid);
}

}  // namespace sparsecast
