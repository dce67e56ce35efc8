// The openpi backend without a server: the msgpack-numpy codec against bytes
// that Python's msgpack wrote (openpi's pack_array / unpack_array hooks; the
// generating script is quoted below), the observation encoding, the action
// mapping against hand-worked values, and the config.
#include "openpi_protocol.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <cstring>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

#include "hilumi/inference/openpi_backend.h"
#include "msgpack_numpy.h"
#include "test_requests.h"

namespace hilumi::inference {
namespace {

namespace mn = internal::msgpack_numpy;

// Written by Python 3.11, msgpack 1.0.3, numpy 1.24.2 with openpi's hook:
//   def pack_array(obj):
//     if isinstance(obj, np.ndarray): return {b"__ndarray__": True, b"data": obj.tobytes(),
//                                             b"dtype": obj.dtype.str, b"shape": obj.shape}
//     if isinstance(obj, np.generic): return {b"__npgeneric__": True, b"data": obj.item(),
//                                             b"dtype": obj.dtype.str}
//     return obj
//   msgpack.packb(x, default=pack_array).hex()
// np.array([1.5, -2.0], dtype=np.float32)
constexpr char kFloat32Vector[] =
    "84c40b5f5f6e6461727261795f5fc3c40464617461c4080000c03f000000c0c4056474797065a33c6634c4057368"
    "6170659102";
// np.arange(6, dtype=np.uint8).reshape(1, 2, 3)
constexpr char kUint8Image[] =
    "84c40b5f5f6e6461727261795f5fc3c40464617461c406000102030405c4056474797065a37c7531c40573686170"
    "6593010203";
// np.array([[1.0, -0.5], [2.0, 300.0]], dtype=">f8")
constexpr char kBigEndianFloat64[] =
    "84c40b5f5f6e6461727261795f5fc3c40464617461c4203ff0000000000000bfe000000000000040000000000000"
    "004072c00000000000c4056474797065a33e6638c4057368617065920202";
// np.float32(0.5), np.int64(-7), np.bool_(True), np.uint16(300)
constexpr char kFloat32Scalar[] =
    "83c40d5f5f6e7067656e657269635f5fc3c40464617461cb3fe0000000000000c4056474797065a33c6634";
constexpr char kInt64Scalar[] =
    "83c40d5f5f6e7067656e657269635f5fc3c40464617461f9c4056474797065a33c6938";
constexpr char kBoolScalar[] =
    "83c40d5f5f6e7067656e657269635f5fc3c40464617461c3c4056474797065a37c6231";
constexpr char kUint16Scalar[] =
    "83c40d5f5f6e7067656e657269635f5fc3c40464617461cd012cc4056474797065a33c7532";
// {"observation/image": np.arange(12, dtype=np.uint8).reshape(2, 2, 3),
//  "observation/state": np.array([0.1, 0.2, 0.3, 1, 0, 0, 0, 0.5], dtype=np.float32),
//  "prompt": "stack the red cube on the blue cube Advantage: positive"}
constexpr char kObservation[] =
    "83b16f62736572766174696f6e2f696d61676584c40b5f5f6e6461727261795f5fc3c40464617461c40c00010203"
    "0405060708090a0bc4056474797065a37c7531c405736861706593020203b16f62736572766174696f6e2f737461"
    "746584c40b5f5f6e6461727261795f5fc3c40464617461c420cdcccc3dcdcc4c3e9a99993e0000803f0000000000"
    "000000000000000000003fc4056474797065a33c6634c40573686170659108a670726f6d7074d937737461636b20"
    "746865207265642063756265206f6e2074686520626c7565206375626520416476616e746167653a20706f736974"
    "697665";
// {"actions": np.arange(6, dtype=np.float32).reshape(2, 3) * 0.5,
//  "server_timing": {"infer_ms": 1.25}}
constexpr char kReply[] =
    "82a7616374696f6e7384c40b5f5f6e6461727261795f5fc3c40464617461c418000000000000003f0000803f0000"
    "c03f0000004000002040c4056474797065a33c6634c4057368617065920203ad7365727665725f74696d696e6781"
    "a8696e6665725f6d73cb3ff4000000000000";
// np.zeros((300, 0), dtype=np.int16)
constexpr char kEmptyInt16[] =
    "84c40b5f5f6e6461727261795f5fc3c40464617461c400c4056474797065a33c6932c405736861706592cd012c00";

std::string Bytes(std::string_view hex) {
  std::string out;
  for (size_t i = 0; i + 1 < hex.size(); i += 2) {
    out.push_back(static_cast<char>(std::stoi(std::string(hex.substr(i, 2)), nullptr, 16)));
  }
  return out;
}

template <typename T>
std::string Raw(std::initializer_list<T> values) {
  std::string out(values.size() * sizeof(T), '\0');
  std::memcpy(out.data(), std::data(values), out.size());
  return out;
}

std::string Packed(const auto& write) {
  msgpack::sbuffer buffer;
  mn::Packer packer(buffer);
  write(packer);
  return std::string(buffer.data(), buffer.size());
}

Result<mn::NdArray> ReadArray(const std::string& bytes) {
  HILUMI_ASSIGN_OR_RETURN(msgpack::object_handle h, mn::Unpack(bytes));
  return mn::ReadNdArray(h.get());
}

Result<mn::NpGeneric> ReadScalar(const std::string& bytes) {
  HILUMI_ASSIGN_OR_RETURN(msgpack::object_handle h, mn::Unpack(bytes));
  return mn::ReadNpGeneric(h.get());
}

TEST(OpenpiMsgpackNumpy, PackNdArrayWritesPythonsBytesForFloat32AndUint8) {
  const uint64_t vector_shape[] = {2};
  EXPECT_EQ(Packed([&](mn::Packer& p) {
              mn::PackNdArray(p, "<f4", vector_shape, Raw<float>({1.5f, -2.0f}));
            }),
            Bytes(kFloat32Vector));
  const uint64_t image_shape[] = {1, 2, 3};
  EXPECT_EQ(Packed([&](mn::Packer& p) {
              mn::PackNdArray(p, "|u1", image_shape, Raw<uint8_t>({0, 1, 2, 3, 4, 5}));
            }),
            Bytes(kUint8Image));
}

TEST(OpenpiMsgpackNumpy, PackNpGenericWritesPythonsBytesForFloatIntBoolAndUint) {
  auto pack = [](mn::NpGeneric s) { return Packed([&](mn::Packer& p) { PackNpGeneric(p, s); }); };
  EXPECT_EQ(pack({"<f4", 0.5}), Bytes(kFloat32Scalar));
  EXPECT_EQ(pack({"<i8", int64_t{-7}}), Bytes(kInt64Scalar));
  EXPECT_EQ(pack({"|b1", true}), Bytes(kBoolScalar));
  EXPECT_EQ(pack({"<u2", uint64_t{300}}), Bytes(kUint16Scalar));
}

TEST(OpenpiMsgpackNumpy, ReadsPythonsBigEndianFloat64Matrix) {
  auto array = ReadArray(Bytes(kBigEndianFloat64));
  ASSERT_TRUE(array.ok()) << array.status().ToString();
  EXPECT_EQ(array->dtype, ">f8");
  EXPECT_EQ(array->shape, (std::vector<uint64_t>{2, 2}));
  auto values = mn::ToDoubles(*array);
  ASSERT_TRUE(values.ok());
  EXPECT_EQ(*values, (std::vector<double>{1.0, -0.5, 2.0, 300.0}));
}

TEST(OpenpiMsgpackNumpy, ReadsPythonsScalarsWithTheirDtypes) {
  auto f = ReadScalar(Bytes(kFloat32Scalar));
  auto i = ReadScalar(Bytes(kInt64Scalar));
  auto b = ReadScalar(Bytes(kBoolScalar));
  auto u = ReadScalar(Bytes(kUint16Scalar));
  ASSERT_TRUE(f.ok() && i.ok() && b.ok() && u.ok());
  EXPECT_EQ(f->dtype, "<f4");
  EXPECT_EQ(std::get<double>(f->value), 0.5);
  EXPECT_EQ(i->dtype, "<i8");
  EXPECT_EQ(std::get<int64_t>(i->value), -7);
  EXPECT_EQ(b->dtype, "|b1");
  EXPECT_TRUE(std::get<bool>(b->value));
  EXPECT_EQ(u->dtype, "<u2");
  EXPECT_EQ(std::get<uint64_t>(u->value), 300u);
}

TEST(OpenpiMsgpackNumpy, RoundTripKeepsDtypeShapeAndBytesOfEverySupportedDtype) {
  for (const char* dtype : {"|b1", "|i1", "<i2", ">i4", "<i8", "|u1", "<u2", "<u4", ">u8", "<f2",
                            "<f4", ">f4", "<f8"}) {
    const uint32_t size = mn::ParseDType(dtype)->itemsize;
    mn::NdArray in{dtype, {3, 1}, std::string(3 * size, '\0')};
    for (size_t i = 0; i < in.data.size(); ++i) in.data[i] = static_cast<char>(i % 2);
    auto out = ReadArray(Packed([&](mn::Packer& p) { mn::PackNdArray(p, in); }));
    ASSERT_TRUE(out.ok()) << dtype << ": " << out.status().ToString();
    EXPECT_EQ(out->dtype, in.dtype);
    EXPECT_EQ(out->shape, in.shape);
    EXPECT_EQ(out->data, in.data) << dtype;
  }
}

TEST(OpenpiMsgpackNumpy, NpGenericRoundTripKeepsDtypeAndValueOfEachKind) {
  const mn::NpGeneric cases[] = {
      {"<f8", -1.25}, {"<i4", int64_t{-40000}}, {"<u8", uint64_t{1} << 63}, {"|b1", false}};
  for (const mn::NpGeneric& in : cases) {
    auto out = ReadScalar(Packed([&](mn::Packer& p) { mn::PackNpGeneric(p, in); }));
    ASSERT_TRUE(out.ok()) << in.dtype << ": " << out.status().ToString();
    EXPECT_EQ(out->dtype, in.dtype);
    EXPECT_EQ(out->value, in.value) << in.dtype;
  }
}

TEST(OpenpiMsgpackNumpy, ToDoublesConvertsHalfSignedUnsignedBoolAndByteOrder) {
  auto values = [](const char* dtype, std::string data) {
    return *mn::ToDoubles(mn::NdArray{dtype, {}, std::move(data)});
  };
  // float16: 0x3c00 = 1, 0xc000 = -2, 0x3800 = 0.5, 0x0001 = 2^-24 (subnormal).
  EXPECT_EQ(values("<f2", Bytes("003c00c000380100")),
            (std::vector<double>{1.0, -2.0, 0.5, std::ldexp(1.0, -24)}));
  EXPECT_EQ(values("<i2", Bytes("ffff0080")), (std::vector<double>{-1.0, -32768.0}));
  EXPECT_EQ(values(">u2", Bytes("012c")), (std::vector<double>{300.0}));
  EXPECT_EQ(values("|b1", Bytes("0001")), (std::vector<double>{0.0, 1.0}));
  EXPECT_EQ(values("<i8", Raw<int64_t>({-7})), (std::vector<double>{-7.0}));
  EXPECT_EQ(values(">f4", Bytes("3fc00000")), (std::vector<double>{1.5}));
}

TEST(OpenpiMsgpackNumpy, ReadsAZeroSizedArray) {
  auto array = ReadArray(Bytes(kEmptyInt16));
  ASSERT_TRUE(array.ok()) << array.status().ToString();
  EXPECT_EQ(array->shape, (std::vector<uint64_t>{300, 0}));
  EXPECT_TRUE(array->data.empty());
}

TEST(OpenpiMsgpackNumpy, ReadsArraysWrittenWithStrKeys) {
  const std::string bytes = Packed([](mn::Packer& p) {
    p.pack_map(4);
    for (const char* key : {"__ndarray__", "data", "dtype", "shape"}) {
      mn::PackStr(p, key);
      if (key[0] == '_') p.pack_true();
      if (key[1] == 'a') p.pack_bin(2), p.pack_bin_body("\x01\x02", 2);
      if (key[1] == 't') mn::PackStr(p, "|u1");
      if (key[1] == 'h') p.pack_array(1), p.pack_uint64(2);
    }
  });
  auto array = ReadArray(bytes);
  ASSERT_TRUE(array.ok()) << array.status().ToString();
  EXPECT_EQ(array->data, "\x01\x02");
}

TEST(OpenpiMsgpackNumpy, RefusesDataOfTheWrongLengthAndUnsupportedDtypes) {
  const uint64_t shape[] = {3};
  auto short_data = ReadArray(Packed([&](mn::Packer& p) {
    mn::PackNdArray(p, "<f4", shape, Raw<float>({1.f, 2.f}));
  }));
  ASSERT_FALSE(short_data.ok());
  EXPECT_NE(short_data.status().message().find("has 8 data bytes, expected 12"), std::string::npos)
      << short_data.status().message();
  for (const char* dtype : {"<c8", "|O", "<U4", "<f16", "<i3", "f"}) {
    auto bad = ReadArray(Packed([&](mn::Packer& p) { mn::PackNdArray(p, dtype, shape, ""); }));
    ASSERT_FALSE(bad.ok()) << dtype;
    EXPECT_NE(bad.status().message().find(std::string("dtype '") + dtype), std::string::npos)
        << bad.status().message();
  }
}

TEST(OpenpiMsgpackNumpy, UnpackRefusesTruncatedAndTrailingBytes) {
  const std::string whole = Bytes(kFloat32Vector);
  auto truncated = mn::Unpack(whole.substr(0, whole.size() - 3));
  ASSERT_FALSE(truncated.ok());
  EXPECT_EQ(truncated.status().code(), StatusCode::kDataLoss);
  auto trailing = mn::Unpack(whole + "\xc0");
  ASSERT_FALSE(trailing.ok());
  EXPECT_NE(trailing.status().message().find("1 trailing bytes"), std::string::npos);
}

TEST(OpenpiProtocol, EncodedObservationIsByteForBytePythonsPackbOfTheSameDict) {
  // A 2x2 PNG (lossless) whose RGB pixels are 0..11, so the decoded frame is exact.
  cv::Mat bgr(2, 2, CV_8UC3);
  for (int i = 0; i < 4; ++i) {
    bgr.at<cv::Vec3b>(i / 2, i % 2) = cv::Vec3b(3 * i + 2, 3 * i + 1, 3 * i);
  }
  std::vector<uint8_t> png;
  ASSERT_TRUE(cv::imencode(".png", bgr, png));
  msg::PolicyRequest r = testing::MakePolicyRequest(60);
  r.observation().third().encoding("png");
  r.observation().third().data(png);
  OpenpiOptions o;
  o.image_width = 2;
  o.image_height = 2;
  o.wrist_image_key = "";  // the Python dict has no wrist camera
  auto bytes = internal::EncodeObservation(r, o);
  ASSERT_TRUE(bytes.ok()) << bytes.status().ToString();
  EXPECT_EQ(*bytes, Bytes(kObservation));
}

TEST(OpenpiProtocol, UndecodableImageIsInvalidArgumentNamingTheCamera) {
  msg::PolicyRequest r = testing::MakePolicyRequest(60);
  r.observation().wrist().data(std::vector<uint8_t>(100, 7));
  auto bytes = internal::EncodeObservation(r, OpenpiOptions{});
  ASSERT_FALSE(bytes.ok());
  EXPECT_EQ(bytes.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(bytes.status().message().find("observation.wrist"), std::string::npos);
}

TEST(OpenpiProtocol, DecodeActionsReadsPythonsReplyAndIgnoresOtherKeys) {
  auto m = internal::DecodeActions(Bytes(kReply));
  ASSERT_TRUE(m.ok()) << m.status().ToString();
  EXPECT_EQ(m->rows, 2u);
  EXPECT_EQ(m->cols, 3u);
  EXPECT_EQ(m->values, (std::vector<double>{0.0, 0.5, 1.0, 1.5, 2.0, 2.5}));
}

TEST(OpenpiProtocol, DecodeActionsNamesWhatAReplyWithoutActionsHas) {
  const std::string bytes = Packed([](mn::Packer& p) {
    p.pack_map(1);
    mn::PackStr(p, "action");
    p.pack_nil();
  });
  auto m = internal::DecodeActions(bytes);
  ASSERT_FALSE(m.ok());
  EXPECT_NE(m.status().message().find("no 'actions' (it is a map with keys [action])"),
            std::string::npos)
      << m.status().message();
}

// A 3 x 10 actions matrix: row k holds px, py, pz = 1 + k, 2 + k, 3 + k, the
// quaternion (2, 0, 0, 0) (norm 2) and gripper 1.5 (above 1) in columns 0..7,
// and NaN in columns 8 and 9.
internal::ActionMatrix ThreeByTen() {
  internal::ActionMatrix m;
  m.rows = 3;
  m.cols = 10;
  for (size_t k = 0; k < m.rows; ++k) {
    const double kd = static_cast<double>(k), nan = std::nan("");
    for (double v : {1.0 + kd, 2.0 + kd, 3.0 + kd, 2.0, 0.0, 0.0, 0.0, 1.5, nan, nan}) {
      m.values.push_back(v);
    }
  }
  return m;
}

msg::ActionPose State(double x, double y, double z) {
  msg::ActionPose s;
  s.position().x(x);
  s.position().y(y);
  s.position().z(z);
  s.orientation().w(1.0);
  s.gripper(0.5);
  return s;
}

TEST(OpenpiActionMapping, TakesTheFirstTRowsNormalisesTheQuaternionAndClampsTheGripper) {
  auto chunk = internal::MapActions(ThreeByTen(), 2, OpenpiOptions{}, State(9, 9, 9));
  ASSERT_TRUE(chunk.ok()) << chunk.status().ToString();
  ASSERT_EQ(chunk->actions().size(), 2u);
  const msg::ActionPose& a = chunk->actions()[1];
  EXPECT_EQ(a.position().x(), 2.0);  // absolute: the state does not enter
  EXPECT_EQ(a.position().y(), 3.0);
  EXPECT_EQ(a.position().z(), 4.0);
  EXPECT_EQ(a.orientation().w(), 1.0);
  EXPECT_EQ(a.orientation().x(), 0.0);
  EXPECT_EQ(a.gripper(), 1.0);
}

TEST(OpenpiActionMapping, ReadsTheConfiguredColumnsOnly) {
  internal::ActionMatrix m = ThreeByTen();
  // Move the pose to columns 9, 8, 7, 6, 5, 4, 3, 2 (NaN where it was).
  for (size_t k = 0; k < m.rows; ++k) {
    std::vector<double> row(m.values.begin() + k * 10, m.values.begin() + k * 10 + 8);
    for (size_t c = 0; c < 10; ++c) m.values[k * 10 + c] = std::nan("");
    for (size_t i = 0; i < 8; ++i) m.values[k * 10 + 9 - i] = row[i];
  }
  OpenpiOptions o;
  o.action_columns = {9, 8, 7, 6, 5, 4, 3, 2};
  auto chunk = internal::MapActions(m, 3, o, State(0, 0, 0));
  ASSERT_TRUE(chunk.ok()) << chunk.status().ToString();
  EXPECT_EQ(chunk->actions()[2].position().x(), 3.0);
  EXPECT_EQ(chunk->actions()[2].position().z(), 5.0);
  EXPECT_EQ(chunk->actions()[2].orientation().w(), 1.0);
}

TEST(OpenpiActionMapping, DeltaPositionsAreOffsetsFromTheRequestState) {
  OpenpiOptions o;
  o.action_positions = OpenpiPositions::kDelta;
  auto chunk = internal::MapActions(ThreeByTen(), 3, o, State(0.5, -1.0, 10.0));
  ASSERT_TRUE(chunk.ok());
  // Row 2 is (3, 4, 5) from the same state, not accumulated over rows.
  EXPECT_EQ(chunk->actions()[2].position().x(), 3.5);
  EXPECT_EQ(chunk->actions()[2].position().y(), 3.0);
  EXPECT_EQ(chunk->actions()[2].position().z(), 15.0);
}

TEST(OpenpiActionMapping, HorizonShorterThanTheChunkIsInvalidArgument) {
  auto chunk = internal::MapActions(ThreeByTen(), 4, OpenpiOptions{}, State(0, 0, 0));
  ASSERT_FALSE(chunk.ok());
  EXPECT_EQ(chunk.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(chunk.status().message().find("chunk_length 4: the openpi policy returns 3 actions"),
            std::string::npos)
      << chunk.status().message();
}

TEST(OpenpiActionMapping, ColumnBeyondTheActionDimensionIsInvalidArgument) {
  OpenpiOptions o;
  o.action_columns = {0, 1, 2, 3, 4, 5, 6, 10};
  auto chunk = internal::MapActions(ThreeByTen(), 1, o, State(0, 0, 0));
  ASSERT_FALSE(chunk.ok());
  EXPECT_EQ(chunk.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(chunk.status().message().find("column 10, but the openpi policy returns 10 values"),
            std::string::npos)
      << chunk.status().message();
}

TEST(OpenpiActionMapping, NonFiniteValueOrZeroQuaternionIsAnInternalErrorNamingTheRow) {
  OpenpiOptions o;
  o.action_columns = {0, 1, 2, 3, 4, 5, 6, 8};  // gripper from a NaN column
  auto nan = internal::MapActions(ThreeByTen(), 1, o, State(0, 0, 0));
  ASSERT_FALSE(nan.ok());
  EXPECT_EQ(nan.status().code(), StatusCode::kInternal);
  EXPECT_NE(nan.status().message().find("actions[0][8] is not finite"), std::string::npos);
  internal::ActionMatrix m = ThreeByTen();
  m.values[10 + 3] = 0.0;  // row 1: quaternion (0, 0, 0, 0)
  auto zero = internal::MapActions(m, 2, OpenpiOptions{}, State(0, 0, 0));
  ASSERT_FALSE(zero.ok());
  EXPECT_NE(zero.status().message().find("actions[1]: quaternion of norm 0"), std::string::npos)
      << zero.status().message();
}

}  // namespace
}  // namespace hilumi::inference
