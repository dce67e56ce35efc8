// msgpack-numpy: how openpi's websocket protocol carries numpy values inside
// msgpack (openpi_client/msgpack_numpy.py).
//
// An array travels as a map of four entries, in this order:
//   __ndarray__: true, data: <bin, the elements in C order>,
//   dtype: <str, numpy's dtype.str such as "<f4" or "|u1">, shape: [<int>...]
// and a numpy scalar as
//   __npgeneric__: true, data: <the value as a plain msgpack scalar>, dtype: <str>.
// Python writes the marker keys as bytes, so on the wire they are msgpack
// bin, not str: openpi finds an array only by the bin key b"__ndarray__". The
// packers here write them the same way (byte for byte what Python writes);
// the readers accept str or bin keys.
//
// Supported dtypes: bool (b1), signed and unsigned integers of 1, 2, 4 and 8
// bytes, float16/32/64, either byte order. Readers are stricter than numpy:
// the data must be exactly product(shape) * itemsize bytes.
//
// Threading: free functions and value types, no shared state.
#ifndef HILUMI_INFERENCE_SRC_MSGPACK_NUMPY_H_
#define HILUMI_INFERENCE_SRC_MSGPACK_NUMPY_H_

#include <cstdint>
#include <msgpack.hpp>
#include <span>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

#include "hilumi/base/status.h"

namespace hilumi::inference::internal::msgpack_numpy {

using Packer = msgpack::packer<msgpack::sbuffer>;

// numpy's dtype string taken apart.
struct DType {
  char kind = 'f';          // 'b' bool, 'i' signed, 'u' unsigned, 'f' float
  uint32_t itemsize = 4;    // bytes per element: 1, 2, 4 or 8
  bool big_endian = false;  // byte order of multi-byte elements
};

// Parses "<f4", ">i8", "|u1", "=f8", "f4" (no order = native = little here).
// INVALID_ARGUMENT for anything else.
Result<DType> ParseDType(std::string_view text);

// One numpy array.
struct NdArray {
  std::string dtype;            // numpy's dtype.str, e.g. "<f4"
  std::vector<uint64_t> shape;  // C order
  std::string data;             // the element bytes
};

// One numpy scalar (np.generic): its dtype and the value Python's item() gives.
// msgpack has one kind of non-negative integer, so such a value reads back as
// uint64_t whatever its dtype; negative ones read as int64_t.
struct NpGeneric {
  std::string dtype;
  std::variant<bool, int64_t, uint64_t, double> value;
};

void PackStr(Packer& packer, std::string_view text);
// Writes an array map; `data` must hold product(shape) * itemsize bytes.
void PackNdArray(Packer& packer, std::string_view dtype, std::span<const uint64_t> shape,
                 std::string_view data);
void PackNdArray(Packer& packer, const NdArray& array);
void PackNpGeneric(Packer& packer, const NpGeneric& scalar);

// Parses exactly one msgpack document of `bytes` (nesting, lengths and
// element counts bounded). DATA_LOSS for malformed or trailing bytes.
Result<msgpack::object_handle> Unpack(std::string_view bytes);

// The value of `key` (a str or bin key) in `map`; nullptr if absent or if
// `map` is not a map.
const msgpack::object* Find(const msgpack::object& map, std::string_view key);

bool IsNdArray(const msgpack::object& value);
bool IsNpGeneric(const msgpack::object& value);

// Reads an array / scalar map. INVALID_ARGUMENT names the missing or bad entry.
Result<NdArray> ReadNdArray(const msgpack::object& value);
Result<NpGeneric> ReadNpGeneric(const msgpack::object& value);

// Every element of `array` as a double, in C order.
Result<std::vector<double>> ToDoubles(const NdArray& array);

}  // namespace hilumi::inference::internal::msgpack_numpy

#endif  // HILUMI_INFERENCE_SRC_MSGPACK_NUMPY_H_
