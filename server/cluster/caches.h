// What the coordinator and the workers keep between frames: the datasets they have opened and
// the transfer functions clients have sent, by (id, version).
#pragma once

#include <cstdint>
#include <deque>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <utility>

#include "bricks.h"
#include "renderer.h"
#include "status.h"
#include "transfer_function.h"

namespace ra {

// A dataset's bricks (voxels read on demand) and a renderer over them.
struct Dataset {
  std::unique_ptr<BrickedVolume> volume;
  std::unique_ptr<Renderer> renderer;
};

// Opens DATA_DIR/ID/meta.json bricked at `edge` (none: the auto edge for its bits). The error
// names the dataset: "unknown dataset 'ID': ..." when it has no readable meta.json, "dataset
// 'ID' cannot be read: ..." when its files are wrong. `id` is a checked id (codec.h). `keep_all`:
// for a process without a memory budget, the bricks' places in one block of huge pages
// (BrickedVolume::keep_all).
Result<Dataset> open_dataset(const std::string& data_dir, const std::string& id,
                             std::optional<int> edge = std::nullopt, bool keep_all = false);

// Transfer functions by (id, version), the oldest forgotten beyond a bound.
class TransferFunctionCache {
 public:
  using Key = std::pair<std::string, uint64_t>;
  static constexpr size_t kCapacity = 1024;

  struct Entry {
    TransferFunction body;
    uint64_t serial = 0;  // unique to this body under this key, in this cache's life
  };

  // A body sent for a key is the truth for it, even if it differs from what was cached (a client
  // that reuses a name); it then gets a new serial. Returns whether the cache changed.
  bool put(const Key& key, const TransferFunction& body);
  const Entry* find(const Key& key) const;
  size_t size() const { return by_key_.size(); }

 private:
  std::map<Key, Entry> by_key_;
  std::deque<Key> order_;  // oldest first
  uint64_t serials_ = 0;
};

}  // namespace ra
