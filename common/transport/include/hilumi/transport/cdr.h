// One serialisation for both vendors: XCDR1 (plain CDR) via fastcdr, with the
// 4-byte RTPS encapsulation header, for the C++ types fastddsgen generates
// from idl/. This is the only encoder and decoder of hilumi samples; the
// backends move the resulting bytes unchanged.
//
// Decoding never trusts its input: a short buffer, an unknown encapsulation
// kind (only CDR_BE 0x0000 and CDR_LE 0x0001 are accepted; XCDR2 and
// parameter lists are not what @final XCDR1 types produce) or a length field
// pointing past the end gives DATA_LOSS, never a crash.
//
// Threading: pure functions; thread-safe.
#ifndef HILUMI_TRANSPORT_CDR_H_
#define HILUMI_TRANSPORT_CDR_H_

#include <fastcdr/Cdr.h>
#include <fastcdr/FastBuffer.h>
#include <fastcdr/exceptions/Exception.h>

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <exception>
#include <span>
#include <string>
#include <vector>

#include "hilumi/base/status.h"
#include "hilumi/msg/message_traits.h"
#include "hilumi/transport/backend.h"

namespace hilumi::transport {

inline constexpr size_t kEncapsulationHeaderSize = 4;

// Checks the encapsulation header of a received sample.
Status CheckEncapsulation(std::span<const uint8_t> sample, const char* type_name);

// Upper bound of the serialised size of `message`, header included.
template <typename T>
size_t CdrMaxSize(const T& message) {
  return kEncapsulationHeaderSize + T::getCdrSerializedSize(message);
}

// Serialises `message` into `destination` (at least CdrMaxSize bytes).
// Returns the bytes written, or 0 if the buffer was too small.
//
// The buffer is zeroed first: fastcdr skips CDR alignment padding without
// writing it, and a sample's bytes must not depend on whatever memory the
// buffer held before (identical bytes for identical messages on every
// vendor, nothing stale leaked onto the wire). That one memset is the only
// pass over the buffer besides serialisation itself (7 us for 300 KB here).
template <typename T>
size_t WriteCdr(const T& message, uint8_t* destination, size_t capacity) {
  std::memset(destination, 0, std::min(capacity, CdrMaxSize(message)));
  eprosima::fastcdr::FastBuffer fast_buffer(reinterpret_cast<char*>(destination), capacity);
  eprosima::fastcdr::Cdr cdr(fast_buffer, eprosima::fastcdr::Cdr::DEFAULT_ENDIAN,
                             eprosima::fastcdr::Cdr::DDS_CDR);
  try {
    cdr.serialize_encapsulation();
    message.serialize(cdr);
  } catch (const eprosima::fastcdr::exception::Exception&) {
    return 0;  // NotEnoughMemoryException: the bound was wrong
  }
  return cdr.getSerializedDataLength();
}

// A sample that serialises `message` straight into the middleware's buffer
// when written. `message` must outlive the Write() call.
template <typename T>
OutgoingSample CdrSample(const T& message) {
  OutgoingSample sample;
  sample.max_size = CdrMaxSize(message);
  sample.context = &message;
  sample.write = [](const void* context, uint8_t* destination, size_t capacity) {
    return WriteCdr(*static_cast<const T*>(context), destination, capacity);
  };
  return sample;
}

// The serialisation as a byte vector (tests, interop checks, spooling).
template <typename T>
std::vector<uint8_t> SerializeCdr(const T& message) {
  std::vector<uint8_t> buffer(CdrMaxSize(message));
  buffer.resize(WriteCdr(message, buffer.data(), buffer.size()));
  return buffer;
}

template <typename T>
Status DeserializeCdr(std::span<const uint8_t> sample, T* out) {
  const char* type_name = msg::MessageTraits<T>::kTypeName;
  HILUMI_RETURN_IF_ERROR(CheckEncapsulation(sample, type_name));
  // FastBuffer wants a mutable pointer; deserialisation only reads from it.
  eprosima::fastcdr::FastBuffer fast_buffer(
      const_cast<char*>(reinterpret_cast<const char*>(sample.data())), sample.size());
  eprosima::fastcdr::Cdr cdr(fast_buffer, eprosima::fastcdr::Cdr::DEFAULT_ENDIAN,
                             eprosima::fastcdr::Cdr::DDS_CDR);
  try {
    cdr.read_encapsulation();
    out->deserialize(cdr);
  } catch (const eprosima::fastcdr::exception::Exception& e) {
    return DataLossError(std::string(type_name) + ": malformed CDR sample of " +
                         std::to_string(sample.size()) + " bytes: " + e.what());
  } catch (const std::exception& e) {
    return DataLossError(std::string(type_name) + ": malformed CDR sample of " +
                         std::to_string(sample.size()) + " bytes: " + e.what());
  }
  return Status::Ok();
}

}  // namespace hilumi::transport

#endif  // HILUMI_TRANSPORT_CDR_H_
