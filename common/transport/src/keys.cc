// Key hashes of keyed hilumi topics, from serialised samples.
#include <openssl/evp.h>

#include <cstring>
#include <string>
#include <vector>

#include "hilumi/transport/backend.h"

namespace hilumi::transport {

Result<KeyHash> KeyHashOfCdr(std::span<const uint8_t> sample, int key_strings) {
  KeyHash hash{};
  if (key_strings <= 0) return hash;
  if (sample.size() < 4) return DataLossError("keyed sample shorter than its 4-byte header");
  const bool little = sample[1] == 1;
  const uint8_t* body = sample.data() + 4;
  const size_t size = sample.size() - 4;
  // The key fields again, as big-endian CDR: what RTPS hashes.
  std::vector<uint8_t> key;
  size_t at = 0;
  for (int i = 0; i < key_strings; ++i) {
    at = (at + 3) & ~size_t{3};  // a string's length is 4-aligned from the body start
    if (at + 4 > size)
      return DataLossError("keyed sample ends inside key string " + std::to_string(i));
    uint32_t length;
    std::memcpy(&length, body + at, 4);
    if (!little) length = __builtin_bswap32(length);
    at += 4;
    if (length == 0 || length > size - at || body[at + length - 1] != 0) {
      return DataLossError("key string " + std::to_string(i) +
                           " of a keyed sample has a bad length " + std::to_string(length));
    }
    while (key.size() % 4 != 0) key.push_back(0);
    const uint32_t be = __builtin_bswap32(length);
    const auto* be_bytes = reinterpret_cast<const uint8_t*>(&be);
    key.insert(key.end(), be_bytes, be_bytes + 4);
    key.insert(key.end(), body + at, body + at + length);
    at += length;
  }
  // Unbounded strings: the key's maximum size exceeds 16 bytes, so RTPS
  // always takes the MD5 digest.
  unsigned int digest_size = 0;
  unsigned char digest[EVP_MAX_MD_SIZE];
  if (EVP_Digest(key.data(), key.size(), digest, &digest_size, EVP_md5(), nullptr) != 1 ||
      digest_size != 16) {
    return InternalError("MD5 of a key failed");
  }
  std::memcpy(hash.data(), digest, 16);
  return hash;
}

}  // namespace hilumi::transport
