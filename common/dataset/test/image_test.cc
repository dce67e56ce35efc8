#include "hilumi/dataset/image.h"

#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>

namespace hilumi::dataset {
namespace {

std::vector<uint8_t> Encode(const cv::Mat& img, const std::string& ext, int quality = 90) {
  std::vector<uint8_t> out;
  std::vector<int> params;
  if (ext == ".jpg") params = {cv::IMWRITE_JPEG_QUALITY, quality};
  cv::imencode(ext, img, out, params);
  return out;
}

cv::Mat Noise(int rows, int cols, int type, int seed) {
  cv::Mat img(rows, cols, type);
  cv::theRNG().state = static_cast<uint64_t>(seed);
  cv::randu(img, cv::Scalar::all(0), cv::Scalar::all(255));
  return img;
}

// Features are computed from DecodeImage(); they must stay what cv::imdecode would give.
TEST(DecodeImage, GivesExactlyTheOpenCvPixelsForJpeg) {
  for (int quality : {50, 90, 100}) {
    for (const cv::Mat& img : {Noise(224, 224, CV_8UC3, quality), Noise(37, 61, CV_8UC3, 2),
                               Noise(48, 32, CV_8UC1, 3)}) {
      const std::vector<uint8_t> jpeg = Encode(img, ".jpg", quality);
      auto mine = DecodeImage(jpeg);
      ASSERT_TRUE(mine.ok()) << mine.status().ToString();
      const cv::Mat theirs = cv::imdecode(jpeg, cv::IMREAD_COLOR);
      ASSERT_EQ(mine->bgr.size(), theirs.size());
      ASSERT_EQ(mine->bgr.type(), CV_8UC3);
      EXPECT_EQ(cv::norm(mine->bgr, theirs, cv::NORM_INF), 0.0) << "quality " << quality;
      EXPECT_EQ(mine->warning, "");
    }
  }
}

TEST(DecodeImage, DecodesPngThroughOpenCv) {
  const cv::Mat img = Noise(20, 30, CV_8UC3, 4);
  auto decoded = DecodeImage(Encode(img, ".png"));
  ASSERT_TRUE(decoded.ok()) << decoded.status().ToString();
  EXPECT_EQ(cv::norm(decoded->bgr, img, cv::NORM_INF), 0.0);
}

TEST(DecodeImage, TruncatedJpegDecodesWithAWarning) {
  std::vector<uint8_t> jpeg = Encode(Noise(64, 64, CV_8UC3, 5), ".jpg");
  jpeg.resize(jpeg.size() / 2);
  auto decoded = DecodeImage(jpeg);
  ASSERT_TRUE(decoded.ok()) << decoded.status().ToString();
  EXPECT_NE(decoded->warning.find("Premature end of JPEG file"), std::string::npos)
      << decoded->warning;
  EXPECT_NE(ImageDefect(jpeg).find("decodes only with a warning: Premature end"),
            std::string::npos);
}

TEST(DecodeImage, RefusesWhatIsNotAnImage) {
  EXPECT_FALSE(DecodeImage({}).ok());
  const std::vector<uint8_t> junk(100, 7);
  auto r = DecodeImage(junk);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("neither a JPEG nor a PNG"), std::string::npos);
  const std::vector<uint8_t> header_only = {0xFF, 0xD8, 0xFF, 0xE0, 0x00};
  auto h = DecodeImage(header_only);
  ASSERT_FALSE(h.ok());
  EXPECT_NE(h.status().message().find("JPEG cannot be decoded"), std::string::npos);
  const std::vector<uint8_t> bmp = Encode(Noise(4, 4, CV_8UC3, 6), ".bmp");
  EXPECT_FALSE(DecodeImage(bmp).ok());
}

TEST(DecodeImage, RefusesImagesLargerThanTheSideLimit) {
  const std::vector<uint8_t> jpeg =
      Encode(cv::Mat(8, kMaxImageSide + 1, CV_8UC3, cv::Scalar(1)), ".jpg");
  auto r = DecodeImage(jpeg);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("more than the 4096 a side"), std::string::npos)
      << r.status().message();
  const std::vector<uint8_t> png =
      Encode(cv::Mat(kMaxImageSide + 1, 2, CV_8UC3, cv::Scalar(1)), ".png");
  EXPECT_FALSE(DecodeImage(png).ok());
}

}  // namespace
}  // namespace hilumi::dataset
