// Thin RAII layer over the HDF5 C API, private to the dataset library.
// Callers must hold an Hdf5Session for every call: the Debian build is not
// thread-safe, and the session keeps HDF5 from printing its error stack while
// hilumi turns errors into Status (and puts the process's own setting back).
#ifndef HILUMI_DATASET_SRC_HDF5_UTIL_H_
#define HILUMI_DATASET_SRC_HDF5_UTIL_H_

#include <hdf5.h>

#include <cstdint>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "hilumi/base/status.h"

namespace hilumi::dataset::h5 {

// Holds the process-wide HDF5 lock. While it lives, HDF5's automatic error printing is off;
// the destructor restores whatever handler the process had before.
class Hdf5Session {
 public:
  Hdf5Session();
  // For a forked child whose parent held the lock across fork(): the child owns a copy of the
  // locked mutex and must not lock it again; only the error handler is switched.
  struct InheritedLock {};
  explicit Hdf5Session(InheritedLock);
  ~Hdf5Session();
  Hdf5Session(const Hdf5Session&) = delete;
  Hdf5Session& operator=(const Hdf5Session&) = delete;

 private:
  std::unique_lock<std::mutex> lock_;
  H5E_auto2_t saved_func_ = nullptr;
  void* saved_data_ = nullptr;
};

// The mutex every Hdf5Session holds; taken across fork() so no thread is inside HDF5 then.
std::mutex& Hdf5Mutex();

// The innermost message of HDF5's current error stack (e.g. "bad object header version
// number"), or "" if it is empty; clears the stack.
std::string LastHdf5Error();

// Owns one hid_t and closes it with the matching H5*close.
class Handle {
 public:
  using Closer = herr_t (*)(hid_t);
  Handle() = default;
  Handle(hid_t id, Closer closer) : id_(id), closer_(closer) {}
  ~Handle() { Reset(); }
  Handle(Handle&& o) noexcept : id_(o.id_), closer_(o.closer_) { o.id_ = -1; }
  Handle& operator=(Handle&& o) noexcept {
    if (this != &o) {
      Reset();
      id_ = o.id_;
      closer_ = o.closer_;
      o.id_ = -1;
    }
    return *this;
  }
  Handle(const Handle&) = delete;
  Handle& operator=(const Handle&) = delete;

  bool valid() const { return id_ >= 0; }
  hid_t get() const { return id_; }
  // Closes now; returns false if HDF5 reported an error (e.g. a failed flush).
  bool Close();

 private:
  void Reset();
  hid_t id_ = -1;
  Closer closer_ = nullptr;
};

// True if every component of an absolute path like "/observations/qpos" exists.
bool PathExists(hid_t file, const std::string& path);

struct DatasetShape {
  std::vector<hsize_t> dims;
  H5T_class_t type_class = H5T_NO_CLASS;
  size_t type_size = 0;
  bool is_signed = false;
  uint64_t nominal_bytes = 0;  // product of dims x type size (saturated at UINT64_MAX)
  uint64_t stored_bytes = 0;   // bytes allocated in the file (H5Dget_storage_size)
  bool filtered = false;       // has a filter pipeline (compression)
};
// Opens a dataset and describes it; error if missing. Also an error when the data cannot be
// what the file holds: unfiltered with fewer bytes stored than its shape needs (the rest would
// be invented fill values), or filtered and expanding more than 1100-fold (beyond what deflate
// can do, i.e. a decompression bomb).
Result<DatasetShape> DescribeDataset(hid_t file, const std::string& path);

// Reads a whole dataset converted to `mem_type` (e.g. H5T_NATIVE_FLOAT).
Status ReadAll(hid_t file, const std::string& path, hid_t mem_type, void* out);
// Reads row `row` of a 2-D dataset of `cols` elements of `mem_type`.
Status ReadRow(hid_t dataset, hsize_t row, hsize_t cols, hid_t mem_type, void* out);

// Creates a group (object times off) or returns an error.
Result<Handle> CreateGroup(hid_t parent, const std::string& name);
// Creates and writes a contiguous, uncompressed dataset with object time tracking off.
Status WriteDataset(hid_t parent, const std::string& name, hid_t file_type, hid_t mem_type,
                    const std::vector<hsize_t>& dims, const void* data);

Status WriteStringAttr(hid_t obj, const std::string& name, const std::string& value);
Status WriteInt64Attr(hid_t obj, const std::string& name, int64_t value);
Status WriteDoubleAttr(hid_t obj, const std::string& name, double value);

// Opens an in-memory file image read-only (HDF5's core driver; nothing touches the disk).
// `bytes` must stay alive while the file is open. Invalid handle if HDF5 refuses it.
Handle OpenFileImage(const void* bytes, size_t size);

// Attribute readers: nullopt if absent, error if present with the wrong type or not a single
// value. Strings are at most kMaxAttributeBytes.
inline constexpr size_t kMaxAttributeBytes = 64 * 1024;
Result<std::optional<std::string>> ReadStringAttr(hid_t obj, const std::string& name);
Result<std::optional<int64_t>> ReadInt64Attr(hid_t obj, const std::string& name);
Result<std::optional<double>> ReadDoubleAttr(hid_t obj, const std::string& name);

}  // namespace hilumi::dataset::h5

#endif  // HILUMI_DATASET_SRC_HDF5_UTIL_H_
