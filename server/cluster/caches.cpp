#include "caches.h"

namespace ra {

Result<Dataset> open_dataset(const std::string& data_dir, const std::string& id,
                             std::optional<int> edge, bool keep_all) {
  auto meta = read_meta(data_dir + "/" + id + "/meta.json");
  if (!meta.ok()) return Status::error("unknown dataset '" + id + "': " + meta.message());
  auto v = BrickedVolume::open(*meta, edge.value_or(auto_brick_edge(meta->bits).edge));
  if (!v.ok()) return Status::error("dataset '" + id + "' cannot be read: " + v.message());
  Dataset d;
  d.volume = std::move(*v);
  if (keep_all) d.volume->keep_all();
  d.renderer = std::make_unique<Renderer>(*d.volume);
  return d;
}

bool TransferFunctionCache::put(const Key& key, const TransferFunction& body) {
  auto it = by_key_.find(key);
  if (it != by_key_.end()) {
    if (transfer_function_to_json(it->second.body) == transfer_function_to_json(body)) return false;
    it->second = {body, ++serials_};
    return true;
  }
  if (by_key_.size() >= kCapacity) {
    by_key_.erase(order_.front());
    order_.pop_front();
  }
  by_key_.emplace(key, Entry{body, ++serials_});
  order_.push_back(key);
  return true;
}

const TransferFunctionCache::Entry* TransferFunctionCache::find(const Key& key) const {
  auto it = by_key_.find(key);
  return it == by_key_.end() ? nullptr : &it->second;
}

}  // namespace ra
