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

#include <cstdint>
#include <exception>
#include <span>
#include <string>
#include <vector>

#include "hilumi/base/status.h"
#include "hilumi/msg/message_traits.h"

namespace hilumi::transport {

inline constexpr size_t kEncapsulationHeaderSize = 4;

// Checks the encapsulation header of a received sample.
Status CheckEncapsulation(std::span<const uint8_t> sample, const char* type_name);

template <typename T>
std::vector<uint8_t> SerializeCdr(const T& message) {
  std::vector<uint8_t> buffer(kEncapsulationHeaderSize + T::getCdrSerializedSize(message));
  eprosima::fastcdr::FastBuffer fast_buffer(reinterpret_cast<char*>(buffer.data()), buffer.size());
  eprosima::fastcdr::Cdr cdr(fast_buffer, eprosima::fastcdr::Cdr::DEFAULT_ENDIAN,
                             eprosima::fastcdr::Cdr::DDS_CDR);
  cdr.serialize_encapsulation();
  message.serialize(cdr);
  buffer.resize(cdr.getSerializedDataLength());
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
