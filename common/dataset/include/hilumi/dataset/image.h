// Decoding of the camera frames stored in episode files.
//
// JPEG frames are decoded with libjpeg directly, so that libjpeg's warnings
// ("Corrupt JPEG data: ...", "Premature end of JPEG file") become part of the
// result instead of lines on stderr: OpenCV's imdecode prints them and
// returns an image as if nothing were wrong. The pixels are the ones
// cv::imdecode(bytes, cv::IMREAD_COLOR) gives for the same bytes (same
// libjpeg, same BGR output; EXIF orientation is not applied). PNG (what
// ReadEpisodeFile() makes of raw frames) goes through OpenCV; any other
// format is refused.
//
// Limits: a frame is at most kMaxImageBytes encoded and kMaxImageSide pixels
// wide and high; a progressive JPEG has at most kMaxJpegScans scans (libjpeg
// otherwise spends unbounded time on crafted files). CMYK JPEGs are refused.
// Threading: free functions, no shared state.
#ifndef HILUMI_DATASET_IMAGE_H_
#define HILUMI_DATASET_IMAGE_H_

#include <cstddef>
#include <cstdint>
#include <opencv2/core.hpp>
#include <span>
#include <string>

#include "hilumi/base/status.h"

namespace hilumi::dataset {

inline constexpr size_t kMaxImageBytes = size_t{16} << 20;
inline constexpr int kMaxImageSide = 4096;
inline constexpr int kMaxJpegScans = 500;

struct DecodedImage {
  cv::Mat bgr;          // 8-bit, 3 channels
  std::string warning;  // libjpeg's first warning about corrupt data; empty if the data is sound
};

// Decodes one encoded frame; an error says why it cannot be decoded at all.
Result<DecodedImage> DecodeImage(std::span<const uint8_t> encoded);

// Why a frame is unusable: it does not decode, or decodes only with a libjpeg warning
// ("decodes only with a warning: Corrupt JPEG data: ..."). Empty if it is sound.
std::string ImageDefect(std::span<const uint8_t> encoded);

}  // namespace hilumi::dataset

#endif  // HILUMI_DATASET_IMAGE_H_
