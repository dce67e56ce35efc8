#include "hdf5_util.h"

#include <H5LTpublic.h>

#include <cstring>
#include <sstream>

namespace hilumi::dataset::h5 {

namespace {

herr_t KeepInnermost(unsigned n, const H5E_error2_t* err, void* out) {
  if (n == 0 && err->desc != nullptr) *static_cast<std::string*>(out) = err->desc;
  return 0;
}

uint64_t SaturatingProduct(const std::vector<hsize_t>& dims, uint64_t element) {
  uint64_t total = element;
  for (hsize_t d : dims) {
    if (d != 0 && total > UINT64_MAX / d) return UINT64_MAX;
    total *= d;
  }
  return total;
}

}  // namespace

std::mutex& Hdf5Mutex() {
  static std::mutex mu;
  return mu;
}

Hdf5Session::Hdf5Session(InheritedLock) {
  H5Eget_auto2(H5E_DEFAULT, &saved_func_, &saved_data_);
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
}

Hdf5Session::Hdf5Session() : lock_(Hdf5Mutex()) {
  // HDF5 prints its error stack to stderr by default; inside hilumi's calls errors become
  // Status instead, and the process's own setting is put back afterwards.
  H5Eget_auto2(H5E_DEFAULT, &saved_func_, &saved_data_);
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
}

Hdf5Session::~Hdf5Session() { H5Eset_auto2(H5E_DEFAULT, saved_func_, saved_data_); }

std::string LastHdf5Error() {
  std::string innermost;
  H5Ewalk2(H5E_DEFAULT, H5E_WALK_DOWNWARD, KeepInnermost, &innermost);
  H5Eclear2(H5E_DEFAULT);
  return innermost;
}

Handle OpenFileImage(const void* bytes, size_t size) {
  // The core driver reads the caller's buffer in place (no copy, never released or written);
  // in the reader's child process that avoids faulting in a private copy of the whole file.
  return Handle(H5LTopen_file_image(const_cast<void*>(bytes), size,
                                    H5LT_FILE_IMAGE_DONT_COPY | H5LT_FILE_IMAGE_DONT_RELEASE),
                H5Fclose);
}

void Handle::Reset() {
  if (id_ >= 0 && closer_ != nullptr) closer_(id_);
  id_ = -1;
}

bool Handle::Close() {
  if (id_ < 0) return true;
  const herr_t rc = closer_(id_);
  id_ = -1;
  return rc >= 0;
}

bool PathExists(hid_t file, const std::string& path) {
  std::string prefix;
  std::stringstream parts(path);
  std::string part;
  while (std::getline(parts, part, '/')) {
    if (part.empty()) continue;
    prefix += "/" + part;
    if (H5Lexists(file, prefix.c_str(), H5P_DEFAULT) <= 0) return false;
  }
  return !prefix.empty();
}

Result<DatasetShape> DescribeDataset(hid_t file, const std::string& path) {
  if (!PathExists(file, path)) return NotFoundError(path + ": missing");
  Handle ds(H5Dopen2(file, path.c_str(), H5P_DEFAULT), H5Dclose);
  if (!ds.valid()) return DataLossError(path + ": exists but is not a readable dataset");
  Handle space(H5Dget_space(ds.get()), H5Sclose);
  Handle type(H5Dget_type(ds.get()), H5Tclose);
  if (!space.valid() || !type.valid()) return DataLossError(path + ": unreadable dataspace");
  DatasetShape shape;
  const int rank = H5Sget_simple_extent_ndims(space.get());
  if (rank < 0 || rank > H5S_MAX_RANK) return DataLossError(path + ": unreadable rank");
  shape.dims.resize(rank);
  if (H5Sget_simple_extent_dims(space.get(), shape.dims.data(), nullptr) < 0) {
    return DataLossError(path + ": unreadable dimensions");
  }
  shape.type_class = H5Tget_class(type.get());
  shape.type_size = H5Tget_size(type.get());
  if (shape.type_class == H5T_INTEGER) shape.is_signed = H5Tget_sign(type.get()) == H5T_SGN_2;
  shape.nominal_bytes = SaturatingProduct(shape.dims, shape.type_size);
  shape.stored_bytes = H5Dget_storage_size(ds.get());
  Handle dcpl(H5Dget_create_plist(ds.get()), H5Pclose);
  shape.filtered = dcpl.valid() && H5Pget_nfilters(dcpl.get()) > 0;
  if (!shape.filtered && shape.stored_bytes < shape.nominal_bytes) {
    return DataLossError(path + ": its shape needs " + std::to_string(shape.nominal_bytes) +
                         " bytes but only " + std::to_string(shape.stored_bytes) +
                         " are stored (truncated, or never written)");
  }
  if (shape.filtered && shape.nominal_bytes / 1100 > shape.stored_bytes) {
    return DataLossError(path + ": " + std::to_string(shape.stored_bytes) +
                         " compressed bytes claim to expand to " +
                         std::to_string(shape.nominal_bytes));
  }
  return shape;
}

Status ReadAll(hid_t file, const std::string& path, hid_t mem_type, void* out) {
  Handle ds(H5Dopen2(file, path.c_str(), H5P_DEFAULT), H5Dclose);
  if (!ds.valid()) return DataLossError(path + ": cannot open dataset");
  if (H5Dread(ds.get(), mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, out) < 0) {
    const std::string why = LastHdf5Error();
    return DataLossError(path + ": read failed (truncated or corrupt file?" +
                         (why.empty() ? std::string() : " HDF5: " + why) + ")");
  }
  return Status::Ok();
}

Status ReadRow(hid_t dataset, hsize_t row, hsize_t cols, hid_t mem_type, void* out) {
  Handle space(H5Dget_space(dataset), H5Sclose);
  const int rank = H5Sget_simple_extent_ndims(space.get());
  if (rank < 1 || rank > H5S_MAX_RANK) return DataLossError("unreadable rank");
  std::vector<hsize_t> start(rank, 0), count;
  std::vector<hsize_t> dims(rank);
  H5Sget_simple_extent_dims(space.get(), dims.data(), nullptr);
  count = dims;
  start[0] = row;
  count[0] = 1;
  if (H5Sselect_hyperslab(space.get(), H5S_SELECT_SET, start.data(), nullptr, count.data(),
                          nullptr) < 0) {
    return InternalError("hyperslab selection failed");
  }
  hsize_t mem_dims[1] = {cols};
  Handle mem(H5Screate_simple(1, mem_dims, nullptr), H5Sclose);
  if (H5Dread(dataset, mem_type, mem.get(), space.get(), H5P_DEFAULT, out) < 0) {
    const std::string why = LastHdf5Error();
    return DataLossError("row " + std::to_string(row) + ": read failed" +
                         (why.empty() ? std::string() : " (HDF5: " + why + ")"));
  }
  return Status::Ok();
}

Result<Handle> CreateGroup(hid_t parent, const std::string& name) {
  Handle gcpl(H5Pcreate(H5P_GROUP_CREATE), H5Pclose);
  H5Pset_obj_track_times(gcpl.get(), false);
  Handle g(H5Gcreate2(parent, name.c_str(), H5P_DEFAULT, gcpl.get(), H5P_DEFAULT), H5Gclose);
  if (!g.valid()) return InternalError("cannot create group " + name);
  return g;
}

Status WriteDataset(hid_t parent, const std::string& name, hid_t file_type, hid_t mem_type,
                    const std::vector<hsize_t>& dims, const void* data) {
  Handle space(H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr), H5Sclose);
  Handle dcpl(H5Pcreate(H5P_DATASET_CREATE), H5Pclose);
  H5Pset_obj_track_times(dcpl.get(), false);
  Handle ds(H5Dcreate2(parent, name.c_str(), file_type, space.get(), H5P_DEFAULT, dcpl.get(),
                       H5P_DEFAULT),
            H5Dclose);
  if (!ds.valid()) return InternalError("cannot create dataset " + name);
  if (H5Dwrite(ds.get(), mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data) < 0) {
    return InternalError("cannot write dataset " + name + " (disk full?)");
  }
  return Status::Ok();
}

namespace {

Handle VlenUtf8Type() {
  Handle type(H5Tcopy(H5T_C_S1), H5Tclose);
  H5Tset_size(type.get(), H5T_VARIABLE);
  H5Tset_cset(type.get(), H5T_CSET_UTF8);
  return type;
}

Status WriteScalarAttr(hid_t obj, const std::string& name, hid_t file_type, hid_t mem_type,
                       const void* value) {
  Handle space(H5Screate(H5S_SCALAR), H5Sclose);
  Handle attr(H5Acreate2(obj, name.c_str(), file_type, space.get(), H5P_DEFAULT, H5P_DEFAULT),
              H5Aclose);
  if (!attr.valid() || H5Awrite(attr.get(), mem_type, value) < 0) {
    return InternalError("cannot write attribute " + name);
  }
  return Status::Ok();
}

Result<std::optional<Handle>> OpenAttr(hid_t obj, const std::string& name) {
  const htri_t exists = H5Aexists(obj, name.c_str());
  if (exists < 0) return DataLossError("attribute " + name + ": unreadable");
  if (exists == 0) return std::optional<Handle>();
  Handle attr(H5Aopen(obj, name.c_str(), H5P_DEFAULT), H5Aclose);
  if (!attr.valid()) return DataLossError("attribute " + name + ": cannot open");
  // Every hilumi attribute is one value; reading an array into one would overrun it.
  Handle space(H5Aget_space(attr.get()), H5Sclose);
  if (!space.valid() || H5Sget_simple_extent_npoints(space.get()) != 1) {
    return InvalidArgumentError("attribute " + name + ": expected a single value");
  }
  return std::optional<Handle>(std::move(attr));
}

}  // namespace

Status WriteStringAttr(hid_t obj, const std::string& name, const std::string& value) {
  Handle type = VlenUtf8Type();
  const char* text = value.c_str();
  return WriteScalarAttr(obj, name, type.get(), type.get(), &text);
}

Status WriteInt64Attr(hid_t obj, const std::string& name, int64_t value) {
  return WriteScalarAttr(obj, name, H5T_STD_I64LE, H5T_NATIVE_INT64, &value);
}

Status WriteDoubleAttr(hid_t obj, const std::string& name, double value) {
  return WriteScalarAttr(obj, name, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, &value);
}

Result<std::optional<std::string>> ReadStringAttr(hid_t obj, const std::string& name) {
  HILUMI_ASSIGN_OR_RETURN(auto attr, OpenAttr(obj, name));
  if (!attr) return std::optional<std::string>();
  Handle type(H5Aget_type(attr->get()), H5Tclose);
  if (H5Tget_class(type.get()) != H5T_STRING) {
    return InvalidArgumentError("attribute " + name + ": expected a string");
  }
  if (H5Tis_variable_str(type.get()) > 0) {
    Handle mem = VlenUtf8Type();
    char* text = nullptr;
    if (H5Aread(attr->get(), mem.get(), &text) < 0) {
      return DataLossError("attribute " + name + ": read failed");
    }
    std::string out =
        text != nullptr ? std::string(text, strnlen(text, kMaxAttributeBytes + 1)) : std::string();
    H5free_memory(text);
    if (out.size() > kMaxAttributeBytes) {
      return InvalidArgumentError("attribute " + name + ": string longer than " +
                                  std::to_string(kMaxAttributeBytes) + " bytes");
    }
    return std::optional<std::string>(std::move(out));
  }
  // Fixed-length strings, as some other writers produce them.
  const size_t size = H5Tget_size(type.get());
  if (size == 0 || size > kMaxAttributeBytes) {
    return InvalidArgumentError("attribute " + name + ": string of " + std::to_string(size) +
                                " bytes, expected 1.." + std::to_string(kMaxAttributeBytes));
  }
  std::string out(size, '\0');
  if (H5Aread(attr->get(), type.get(), out.data()) < 0) {
    return DataLossError("attribute " + name + ": read failed");
  }
  out.resize(out.find('\0') == std::string::npos ? size : out.find('\0'));
  return std::optional<std::string>(std::move(out));
}

Result<std::optional<int64_t>> ReadInt64Attr(hid_t obj, const std::string& name) {
  HILUMI_ASSIGN_OR_RETURN(auto attr, OpenAttr(obj, name));
  if (!attr) return std::optional<int64_t>();
  Handle type(H5Aget_type(attr->get()), H5Tclose);
  if (H5Tget_class(type.get()) != H5T_INTEGER) {
    return InvalidArgumentError("attribute " + name + ": expected an integer");
  }
  int64_t value = 0;
  if (H5Aread(attr->get(), H5T_NATIVE_INT64, &value) < 0) {
    return DataLossError("attribute " + name + ": read failed");
  }
  return std::optional<int64_t>(value);
}

Result<std::optional<double>> ReadDoubleAttr(hid_t obj, const std::string& name) {
  HILUMI_ASSIGN_OR_RETURN(auto attr, OpenAttr(obj, name));
  if (!attr) return std::optional<double>();
  Handle type(H5Aget_type(attr->get()), H5Tclose);
  const H5T_class_t cls = H5Tget_class(type.get());
  if (cls != H5T_FLOAT && cls != H5T_INTEGER) {
    return InvalidArgumentError("attribute " + name + ": expected a number");
  }
  double value = 0;
  if (H5Aread(attr->get(), H5T_NATIVE_DOUBLE, &value) < 0) {
    return DataLossError("attribute " + name + ": read failed");
  }
  return std::optional<double>(value);
}

}  // namespace hilumi::dataset::h5
