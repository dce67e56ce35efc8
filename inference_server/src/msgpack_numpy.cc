#include "msgpack_numpy.h"

#include <bit>
#include <cmath>
#include <cstring>
#include <limits>
#include <string>

namespace hilumi::inference::internal::msgpack_numpy {
namespace {

constexpr std::string_view kNdArrayKey = "__ndarray__";
constexpr std::string_view kNpGenericKey = "__npgeneric__";

// Bounds for what a reply may declare: a policy reply is a few kilobytes.
constexpr size_t kMaxElements = 1 << 20;  // per array or map
constexpr size_t kMaxBytes = 64 << 20;    // per str or bin
constexpr size_t kMaxDepth = 32;

// Marker and field keys are bytes in Python, hence bin on the wire.
void PackKey(Packer& packer, std::string_view key) {
  packer.pack_bin(static_cast<uint32_t>(key.size()));
  packer.pack_bin_body(key.data(), static_cast<uint32_t>(key.size()));
}

std::optional<std::string_view> Text(const msgpack::object& o) {
  if (o.type == msgpack::type::STR) return std::string_view(o.via.str.ptr, o.via.str.size);
  if (o.type == msgpack::type::BIN) return std::string_view(o.via.bin.ptr, o.via.bin.size);
  return std::nullopt;
}

std::string TypeName(const msgpack::object& o) {
  switch (o.type) {
    case msgpack::type::NIL:
      return "nil";
    case msgpack::type::BOOLEAN:
      return "a bool";
    case msgpack::type::POSITIVE_INTEGER:
    case msgpack::type::NEGATIVE_INTEGER:
      return "an integer";
    case msgpack::type::FLOAT32:
    case msgpack::type::FLOAT64:
      return "a float";
    case msgpack::type::STR:
      return "a str";
    case msgpack::type::BIN:
      return "a bin";
    case msgpack::type::ARRAY:
      return "an array";
    case msgpack::type::MAP:
      return "a map";
    default:
      return "an ext";
  }
}

Result<std::string> DTypeEntry(const msgpack::object& value, const char* what) {
  const msgpack::object* dtype = Find(value, "dtype");
  if (dtype == nullptr) return InvalidArgumentError(std::string(what) + " has no dtype");
  const auto text = Text(*dtype);
  if (!text) {
    return InvalidArgumentError(std::string(what) + " dtype is " + TypeName(*dtype) +
                                ", expected a str");
  }
  HILUMI_RETURN_IF_ERROR(ParseDType(*text).status().WithContext(what));
  return std::string(*text);
}

double HalfToDouble(uint16_t h) {
  const int exponent = (h >> 10) & 0x1f;
  const int mantissa = h & 0x3ff;
  const double sign = (h & 0x8000) ? -1.0 : 1.0;
  if (exponent == 0) return sign * std::ldexp(mantissa, -24);
  if (exponent == 31) {
    return mantissa == 0 ? sign * std::numeric_limits<double>::infinity()
                         : std::numeric_limits<double>::quiet_NaN();
  }
  return sign * std::ldexp(mantissa + 1024, exponent - 25);
}

// One element of `size` bytes at `p` as an unsigned integer in host order.
uint64_t LoadBits(const char* p, uint32_t size, bool big_endian) {
  uint64_t bits = 0;
  for (uint32_t b = 0; b < size; ++b) {
    const uint64_t byte = static_cast<unsigned char>(p[big_endian ? b : size - 1 - b]);
    bits = (bits << 8) | byte;
  }
  return bits;
}

double ElementToDouble(const DType& t, uint64_t bits) {
  switch (t.kind) {
    case 'b':
      return bits != 0 ? 1.0 : 0.0;
    case 'u':
      return static_cast<double>(bits);
    case 'i': {
      const uint32_t shift = 64 - 8 * t.itemsize;  // sign-extend
      return static_cast<double>(static_cast<int64_t>(bits << shift) >> shift);
    }
    default:
      if (t.itemsize == 2) return HalfToDouble(static_cast<uint16_t>(bits));
      if (t.itemsize == 4) return std::bit_cast<float>(static_cast<uint32_t>(bits));
      return std::bit_cast<double>(bits);
  }
}

}  // namespace

Result<DType> ParseDType(std::string_view text) {
  const std::string bad = "dtype '" + std::string(text) + "'";
  std::string_view rest = text;
  DType t;
  if (!rest.empty() && (rest[0] == '<' || rest[0] == '>' || rest[0] == '|' || rest[0] == '=')) {
    t.big_endian = rest[0] == '>';
    rest.remove_prefix(1);
  }
  if (rest.size() != 2 || std::string_view("biuf").find(rest[0]) == std::string_view::npos) {
    return InvalidArgumentError(bad + " is not supported (expected b1, i1..i8, u1..u8, f2..f8)");
  }
  t.kind = rest[0];
  t.itemsize = static_cast<uint32_t>(rest[1] - '0');
  const bool ok = t.kind == 'b' ? t.itemsize == 1
                  : t.kind == 'f'
                      ? (t.itemsize == 2 || t.itemsize == 4 || t.itemsize == 8)
                      : (t.itemsize == 1 || t.itemsize == 2 || t.itemsize == 4 || t.itemsize == 8);
  if (!ok) return InvalidArgumentError(bad + " has an unsupported item size");
  return t;
}

void PackStr(Packer& packer, std::string_view text) {
  packer.pack_str(static_cast<uint32_t>(text.size()));
  packer.pack_str_body(text.data(), static_cast<uint32_t>(text.size()));
}

void PackNdArray(Packer& packer, std::string_view dtype, std::span<const uint64_t> shape,
                 std::string_view data) {
  packer.pack_map(4);
  PackKey(packer, kNdArrayKey);
  packer.pack_true();
  PackKey(packer, "data");
  packer.pack_bin(static_cast<uint32_t>(data.size()));
  packer.pack_bin_body(data.data(), static_cast<uint32_t>(data.size()));
  PackKey(packer, "dtype");
  PackStr(packer, dtype);
  PackKey(packer, "shape");
  packer.pack_array(static_cast<uint32_t>(shape.size()));
  for (uint64_t d : shape) packer.pack_uint64(d);
}

void PackNdArray(Packer& packer, const NdArray& array) {
  PackNdArray(packer, array.dtype, array.shape, array.data);
}

void PackNpGeneric(Packer& packer, const NpGeneric& scalar) {
  packer.pack_map(3);
  PackKey(packer, kNpGenericKey);
  packer.pack_true();
  PackKey(packer, "data");
  if (const bool* b = std::get_if<bool>(&scalar.value)) {
    *b ? packer.pack_true() : packer.pack_false();
  } else if (const int64_t* i = std::get_if<int64_t>(&scalar.value)) {
    packer.pack_int64(*i);
  } else if (const uint64_t* u = std::get_if<uint64_t>(&scalar.value)) {
    packer.pack_uint64(*u);
  } else {
    packer.pack_double(std::get<double>(scalar.value));
  }
  PackKey(packer, "dtype");
  PackStr(packer, scalar.dtype);
}

Result<msgpack::object_handle> Unpack(std::string_view bytes) {
  const msgpack::unpack_limit limit(kMaxElements, kMaxElements, kMaxBytes, kMaxBytes, 0, kMaxDepth);
  size_t offset = 0;
  try {
    msgpack::object_handle handle =
        msgpack::unpack(bytes.data(), bytes.size(), offset, nullptr, nullptr, limit);
    if (offset != bytes.size()) {
      return DataLossError("msgpack: " + std::to_string(bytes.size() - offset) +
                           " trailing bytes after the first " + std::to_string(offset));
    }
    return handle;
  } catch (const msgpack::insufficient_bytes&) {
    return DataLossError("msgpack: truncated after " + std::to_string(bytes.size()) + " bytes");
  } catch (const msgpack::size_overflow& e) {
    return DataLossError(std::string("msgpack: a size is beyond the limits: ") + e.what());
  } catch (const std::exception& e) {
    return DataLossError(std::string("msgpack: not decodable: ") + e.what());
  }
}

const msgpack::object* Find(const msgpack::object& map, std::string_view key) {
  if (map.type != msgpack::type::MAP) return nullptr;
  for (uint32_t i = 0; i < map.via.map.size; ++i) {
    const msgpack::object_kv& kv = map.via.map.ptr[i];
    if (Text(kv.key) == key) return &kv.val;
  }
  return nullptr;
}

bool IsNdArray(const msgpack::object& value) { return Find(value, kNdArrayKey) != nullptr; }
bool IsNpGeneric(const msgpack::object& value) { return Find(value, kNpGenericKey) != nullptr; }

Result<NdArray> ReadNdArray(const msgpack::object& value) {
  if (!IsNdArray(value)) {
    return InvalidArgumentError("expected a numpy array (a map with __ndarray__), got " +
                                TypeName(value));
  }
  NdArray array;
  HILUMI_ASSIGN_OR_RETURN(array.dtype, DTypeEntry(value, "array"));
  const msgpack::object* shape = Find(value, "shape");
  if (shape == nullptr || shape->type != msgpack::type::ARRAY) {
    return InvalidArgumentError("array shape is " +
                                (shape ? TypeName(*shape) : std::string("missing")) +
                                ", expected an array of sizes");
  }
  // Overflow-safe: every dimension and the running product stay <= kMaxBytes.
  uint64_t elements = 1;
  for (uint32_t i = 0; i < shape->via.array.size; ++i) {
    const msgpack::object& d = shape->via.array.ptr[i];
    if (d.type != msgpack::type::POSITIVE_INTEGER || d.via.u64 > kMaxBytes) {
      return InvalidArgumentError("array shape[" + std::to_string(i) + "] is not a size in 0.." +
                                  std::to_string(kMaxBytes));
    }
    array.shape.push_back(d.via.u64);
    elements = elements * d.via.u64 > kMaxBytes ? kMaxBytes + 1 : elements * d.via.u64;
  }
  const msgpack::object* data = Find(value, "data");
  if (data == nullptr || data->type != msgpack::type::BIN) {
    return InvalidArgumentError(
        "array data is " + (data ? TypeName(*data) : std::string("missing")) + ", expected a bin");
  }
  const uint64_t expected = elements * ParseDType(array.dtype)->itemsize;
  if (data->via.bin.size != expected) {
    return InvalidArgumentError(
        "array of dtype " + array.dtype + " and " + std::to_string(elements) + " elements has " +
        std::to_string(data->via.bin.size) + " data bytes, expected " + std::to_string(expected));
  }
  array.data.assign(data->via.bin.ptr, data->via.bin.size);
  return array;
}

Result<NpGeneric> ReadNpGeneric(const msgpack::object& value) {
  if (!IsNpGeneric(value)) {
    return InvalidArgumentError("expected a numpy scalar (a map with __npgeneric__), got " +
                                TypeName(value));
  }
  NpGeneric scalar;
  HILUMI_ASSIGN_OR_RETURN(scalar.dtype, DTypeEntry(value, "scalar"));
  const msgpack::object* data = Find(value, "data");
  if (data == nullptr) return InvalidArgumentError("scalar has no data");
  switch (data->type) {
    case msgpack::type::BOOLEAN:
      scalar.value = data->via.boolean;
      break;
    case msgpack::type::POSITIVE_INTEGER:
      scalar.value = data->via.u64;
      break;
    case msgpack::type::NEGATIVE_INTEGER:
      scalar.value = data->via.i64;
      break;
    case msgpack::type::FLOAT32:
    case msgpack::type::FLOAT64:
      scalar.value = data->via.f64;
      break;
    default:
      return InvalidArgumentError("scalar data is " + TypeName(*data) +
                                  ", expected a bool, integer or float");
  }
  return scalar;
}

Result<std::vector<double>> ToDoubles(const NdArray& array) {
  HILUMI_ASSIGN_OR_RETURN(const DType t, ParseDType(array.dtype));
  if (array.data.size() % t.itemsize != 0) {
    return InvalidArgumentError("array data of " + std::to_string(array.data.size()) +
                                " bytes is not a whole number of " + array.dtype + " elements");
  }
  std::vector<double> out(array.data.size() / t.itemsize);
  for (size_t i = 0; i < out.size(); ++i) {
    out[i] = ElementToDouble(t, LoadBits(array.data.data() + i * t.itemsize, t.itemsize,
                                         t.big_endian && t.itemsize > 1));
  }
  return out;
}

}  // namespace hilumi::inference::internal::msgpack_numpy
