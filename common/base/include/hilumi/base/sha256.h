// SHA-256 digests as lower-case hex, for manifests, model files and anything
// else that must notice changed bytes.
//
// Sha256 is an incremental hasher (OpenSSL's EVP underneath); the free
// functions hash a byte string or a regular file in one call.
// Threading: a Sha256 object is used by one thread at a time; the free
// functions share no state.
#ifndef HILUMI_BASE_SHA256_H_
#define HILUMI_BASE_SHA256_H_

#include <memory>
#include <string>
#include <string_view>

#include "hilumi/base/status.h"

namespace hilumi {

class Sha256 {
 public:
  Sha256();
  ~Sha256();
  Sha256(const Sha256&) = delete;
  Sha256& operator=(const Sha256&) = delete;

  void Update(const void* data, size_t size);
  void Update(std::string_view data) { Update(data.data(), data.size()); }
  // The digest of everything passed to Update(); the hasher cannot be used afterwards.
  std::string HexDigest();

 private:
  struct Context;
  std::unique_ptr<Context> context_;
};

// SHA-256 of a byte string as 64 lower-case hex characters.
std::string Sha256Hex(std::string_view data);
inline std::string Sha256Hex(const void* data, size_t size) {
  return Sha256Hex(std::string_view(static_cast<const char*>(data), size));
}

// SHA-256 of a regular file's bytes, read in 64 KiB blocks (any size, constant memory).
// Errors as ReadFileBytes(); a directory, pipe or device is refused.
Result<std::string> Sha256File(const std::string& path);

}  // namespace hilumi

#endif  // HILUMI_BASE_SHA256_H_
