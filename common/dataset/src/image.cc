#include "hilumi/dataset/image.h"

// jpeglib.h needs FILE and size_t declared first.
#include <jpeglib.h>

#include <algorithm>
#include <csetjmp>
#include <cstdio>
#include <opencv2/imgcodecs.hpp>

namespace hilumi::dataset {
namespace {

// libjpeg reports fatal errors through error_exit (which must not return) and corrupt data
// through emit_message(-1). Both are caught here instead of printed.
struct ErrorManager {
  jpeg_error_mgr pub;
  std::jmp_buf jump;
  char error[JMSG_LENGTH_MAX];
  char warning[JMSG_LENGTH_MAX];
  long warnings;
  bool too_many_scans;
};

void OnError(j_common_ptr cinfo) {
  auto* mgr = reinterpret_cast<ErrorManager*>(cinfo->err);
  (*cinfo->err->format_message)(cinfo, mgr->error);
  std::longjmp(mgr->jump, 1);
}

void OnMessage(j_common_ptr cinfo, int level) {
  if (level >= 0) return;  // trace messages
  auto* mgr = reinterpret_cast<ErrorManager*>(cinfo->err);
  if (mgr->warnings++ == 0) (*cinfo->err->format_message)(cinfo, mgr->warning);
}

// Stops progressive files with absurd scan counts (the TurboJPEG API's limit, by hand).
struct ScanLimit {
  jpeg_progress_mgr pub;
  ErrorManager* errors;
};

void OnProgress(j_common_ptr cinfo) {
  auto* limit = reinterpret_cast<ScanLimit*>(cinfo->progress);
  auto* dinfo = reinterpret_cast<j_decompress_ptr>(cinfo);
  if (cinfo->is_decompressor && dinfo->input_scan_number > kMaxJpegScans) {
    limit->errors->too_many_scans = true;
    std::snprintf(limit->errors->error, sizeof limit->errors->error,
                  "progressive JPEG with more than %d scans", kMaxJpegScans);
    std::longjmp(limit->errors->jump, 1);
  }
}

bool IsJpeg(std::span<const uint8_t> b) { return b.size() >= 3 && b[0] == 0xFF && b[1] == 0xD8; }

bool IsPng(std::span<const uint8_t> b) {
  static constexpr uint8_t kSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1A, '\n'};
  return b.size() >= 8 && std::equal(kSignature, kSignature + 8, b.begin());
}

uint32_t BigEndian32(std::span<const uint8_t> b, size_t at) {
  return (uint32_t{b[at]} << 24) | (uint32_t{b[at + 1]} << 16) | (uint32_t{b[at + 2]} << 8) |
         b[at + 3];
}

std::string Dims(unsigned w, unsigned h) { return std::to_string(w) + "x" + std::to_string(h); }

// Everything that must survive a longjmp lives in this frame and is declared before setjmp.
Result<DecodedImage> DecodeJpeg(std::span<const uint8_t> encoded) {
  jpeg_decompress_struct cinfo{};
  ErrorManager errors{};
  ScanLimit limit{};
  DecodedImage out;
  std::string refusal;
  cinfo.err = jpeg_std_error(&errors.pub);
  errors.pub.error_exit = OnError;
  errors.pub.emit_message = OnMessage;
  limit.pub.progress_monitor = OnProgress;
  limit.errors = &errors;
  if (setjmp(errors.jump) != 0) {
    jpeg_destroy_decompress(&cinfo);
    return InvalidArgumentError(std::string("JPEG cannot be decoded: ") + errors.error);
  }
  jpeg_create_decompress(&cinfo);
  cinfo.progress = &limit.pub;
  jpeg_mem_src(&cinfo, encoded.data(), static_cast<unsigned long>(encoded.size()));
  jpeg_read_header(&cinfo, TRUE);
  if (cinfo.image_width > static_cast<unsigned>(kMaxImageSide) ||
      cinfo.image_height > static_cast<unsigned>(kMaxImageSide)) {
    refusal = "JPEG of " + Dims(cinfo.image_width, cinfo.image_height) + " pixels, more than the " +
              std::to_string(kMaxImageSide) + " a side allowed";
  } else if (cinfo.num_components == 4) {
    refusal = "CMYK JPEG, expected a colour or grey camera frame";
  }
  if (!refusal.empty()) {
    jpeg_destroy_decompress(&cinfo);
    return InvalidArgumentError(refusal);
  }
  cinfo.out_color_space = JCS_EXT_BGR;  // what OpenCV asks libjpeg-turbo for
  cinfo.out_color_components = 3;
  jpeg_start_decompress(&cinfo);
  out.bgr.create(static_cast<int>(cinfo.output_height), static_cast<int>(cinfo.output_width),
                 CV_8UC3);
  while (cinfo.output_scanline < cinfo.output_height) {
    JSAMPROW row = out.bgr.ptr<uint8_t>(static_cast<int>(cinfo.output_scanline));
    jpeg_read_scanlines(&cinfo, &row, 1);
  }
  jpeg_finish_decompress(&cinfo);
  jpeg_destroy_decompress(&cinfo);
  if (errors.warnings > 0) out.warning = errors.warning;
  return out;
}

}  // namespace

Result<DecodedImage> DecodeImage(std::span<const uint8_t> encoded) {
  if (encoded.empty()) return InvalidArgumentError("empty image");
  if (encoded.size() > kMaxImageBytes) {
    return InvalidArgumentError(std::to_string(encoded.size()) + " bytes, more than the " +
                                std::to_string(kMaxImageBytes >> 20) + " MiB a frame may have");
  }
  if (IsJpeg(encoded)) return DecodeJpeg(encoded);
  if (!IsPng(encoded)) return InvalidArgumentError("neither a JPEG nor a PNG image");
  // The size in the IHDR chunk, checked before OpenCV allocates for it.
  if (encoded.size() < 24) return InvalidArgumentError("PNG shorter than its header");
  const uint32_t width = BigEndian32(encoded, 16), height = BigEndian32(encoded, 20);
  if (width > static_cast<uint32_t>(kMaxImageSide) ||
      height > static_cast<uint32_t>(kMaxImageSide)) {
    return InvalidArgumentError("PNG of " + Dims(width, height) + " pixels, more than the " +
                                std::to_string(kMaxImageSide) + " a side allowed");
  }
  const cv::Mat raw(1, static_cast<int>(encoded.size()), CV_8UC1,
                    const_cast<uint8_t*>(encoded.data()));
  DecodedImage out;
  try {
    out.bgr = cv::imdecode(raw, cv::IMREAD_COLOR);
  } catch (const cv::Exception& e) {
    return InvalidArgumentError(std::string("OpenCV cannot decode it: ") + e.what());
  }
  if (out.bgr.empty()) return InvalidArgumentError("OpenCV cannot decode the PNG");
  return out;
}

std::string ImageDefect(std::span<const uint8_t> encoded) {
  auto decoded = DecodeImage(encoded);
  if (!decoded.ok()) return decoded.status().message();
  if (!decoded->warning.empty()) return "decodes only with a warning: " + decoded->warning;
  return "";
}

}  // namespace hilumi::dataset
