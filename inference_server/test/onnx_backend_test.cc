// The onnx backend against tiny models that make_onnx_models.py builds at test
// time, with outputs that the same script works out with numpy (an independent
// forward pass, noise generator and post-processing).
#include "hilumi/inference/onnx_backend.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

#include "hilumi/base/file_util.h"
#include "hilumi/base/json.h"
#include "hilumi/base/sha256.h"
#include "hilumi/config/yaml.h"
#include "hilumi/inference/backend.h"
#include "hilumi/testing/temp_dir.h"
#include "test_requests.h"

namespace hilumi::inference {
namespace {

using nlohmann::json;

constexpr double kTolerance = 1e-4;

class OnnxTest : public ::testing::Test {
 protected:
  // Runs the generator once per process (ctest runs each case as its own process).
  static void SetUpTestSuite() {
    dir_ = new std::string(hilumi::testing::FreshTempDir("onnx-models"));
    const std::string command = std::string(HILUMI_PYTHON) + " " + HILUMI_ONNX_MODEL_SCRIPT + " " +
                                *dir_ + " > " + *dir_ + "/generator.log 2>&1";
    if (std::system(command.c_str()) != 0) {
      *error_ = "the model generator failed: " + command;
      return;
    }
    auto text = ReadFileBytes(*dir_ + "/expected.json", 1 << 24);
    if (!text.ok()) {
      *error_ = text.status().ToString();
      return;
    }
    auto parsed = ParseJson(*text, "expected.json");
    if (!parsed.ok()) {
      *error_ = parsed.status().ToString();
      return;
    }
    expected_ = new json(std::move(*parsed));
  }

  static void TearDownTestSuite() {
    std::filesystem::remove_all(*dir_);
    delete dir_;
    delete expected_;
    dir_ = nullptr;
    expected_ = nullptr;
  }

  void SetUp() override { ASSERT_NE(expected_, nullptr) << *error_; }

  static std::string Path(const std::string& name) { return *dir_ + "/" + name; }
  static const json& Expected() { return *expected_; }

  static ModelSpec Spec(const std::string& file, msg::ModelKind kind = msg::MODEL_POLICY) {
    ModelSpec spec;
    spec.version = "v1";
    spec.kind = kind;
    spec.uri = Path(file);
    return spec;
  }

  // The options the expected outputs assume.
  static OnnxOptions Options() {
    OnnxOptions o;
    o.seed = Expected()["seed"].get<uint64_t>();
    return o;
  }

  static std::unique_ptr<OnnxPolicyModel> LoadPolicy(const std::string& file,
                                                     const OnnxOptions& options) {
    auto model = OnnxPolicyModel::Load(Spec(file), options);
    EXPECT_TRUE(model.ok()) << model.status().ToString();
    return model.ok() ? std::move(*model) : nullptr;
  }

  static std::unique_ptr<OnnxAdvantageScorer> LoadAdvantage(const std::string& file) {
    auto model = OnnxAdvantageScorer::Load(Spec(file, msg::MODEL_ADVANTAGE), Options());
    EXPECT_TRUE(model.ok()) << model.status().ToString();
    return model.ok() ? std::move(*model) : nullptr;
  }

  static std::vector<uint8_t> Png(const std::string& name) {
    std::ifstream in(Path(name), std::ios::binary);
    return std::vector<uint8_t>(std::istreambuf_iterator<char>(in), {});
  }

  static void SetImage(msg::Image* image, const std::string& file) {
    image->encoding("png");
    image->width(Expected()["image_size"][0].get<uint32_t>());
    image->height(Expected()["image_size"][1].get<uint32_t>());
    image->data(Png(file));
  }

  static void SetState(msg::ActionPose* p, const json& s) {
    p->position().x(s[0].get<double>());
    p->position().y(s[1].get<double>());
    p->position().z(s[2].get<double>());
    p->orientation().w(s[3].get<double>());
    p->orientation().x(s[4].get<double>());
    p->orientation().y(s[5].get<double>());
    p->orientation().z(s[6].get<double>());
    p->gripper(s[7].get<double>());
  }

  // The request of policy case `i` of expected.json.
  static msg::PolicyRequest PolicyCase(size_t i) {
    const json& c = Expected()["policy"][i];
    msg::PolicyRequest r = testing::MakePolicyRequest(1);
    msg::Observation& o = r.observation();
    o.id().site(c["id"]["site"].get<std::string>());
    o.id().station(c["id"]["station"].get<std::string>());
    o.id().episode(c["id"]["episode"].get<std::string>());
    o.id().frame(c["id"]["frame"].get<uint64_t>());
    SetImage(&o.wrist(), c["wrist"].get<std::string>());
    SetImage(&o.third(), c["third"].get<std::string>());
    SetState(&o.state(), c["state"]);
    r.num_samples(c["num_samples"].get<uint32_t>());
    r.chunk_length(Expected()["chunk_length"].get<uint32_t>());
    return r;
  }

  static void SetObservation(msg::Observation* o, const json& c) {
    SetImage(&o->wrist(), c["wrist"].get<std::string>());
    SetImage(&o->third(), c["third"].get<std::string>());
    SetState(&o->state(), c["state"]);
  }

  static msg::AdvantageRequest AdvantageCase(size_t i) {
    const json& c = Expected()["advantage"][i];
    msg::AdvantageRequest r = testing::MakeAdvantageRequest(100);
    SetObservation(&r.earlier(), c["earlier"]);
    SetObservation(&r.current(), c["current"]);
    return r;
  }

  static std::vector<const msg::PolicyRequest*> Pointers(const std::vector<msg::PolicyRequest>& v) {
    std::vector<const msg::PolicyRequest*> out;
    for (const auto& r : v) out.push_back(&r);
    return out;
  }

  static std::vector<const msg::AdvantageRequest*> Pointers(
      const std::vector<msg::AdvantageRequest>& v) {
    std::vector<const msg::AdvantageRequest*> out;
    for (const auto& r : v) out.push_back(&r);
    return out;
  }

  // Every pose of `chunks` within kTolerance of `expected` ([N][T][8]); `length` actions each.
  static void ExpectChunksNear(const Result<std::vector<msg::ActionChunk>>& chunks,
                               const json& expected, size_t length) {
    ASSERT_TRUE(chunks.ok()) << chunks.status().ToString();
    ASSERT_EQ(chunks->size(), expected.size());
    for (size_t n = 0; n < expected.size(); ++n) {
      ASSERT_EQ((*chunks)[n].actions().size(), length);
      for (size_t k = 0; k < length; ++k) {
        const msg::ActionPose& p = (*chunks)[n].actions()[k];
        const double got[8] = {p.position().x(),    p.position().y(),    p.position().z(),
                               p.orientation().w(), p.orientation().x(), p.orientation().y(),
                               p.orientation().z(), p.gripper()};
        for (int e = 0; e < 8; ++e) {
          EXPECT_NEAR(got[e], expected[n][k][e].get<double>(), kTolerance)
              << "sample " << n << ", action " << k << ", element " << e;
        }
      }
    }
  }

  static void ExpectLoadRefused(const Status& status, StatusCode code,
                                const std::vector<std::string>& words) {
    ASSERT_FALSE(status.ok()) << "loaded; expected a refusal";
    EXPECT_EQ(status.code(), code) << status.ToString();
    for (const std::string& w : words) {
      EXPECT_NE(status.message().find(w), std::string::npos)
          << "'" << w << "' missing from: " << status.message();
    }
  }

  static std::string* dir_;
  static json* expected_;
  static std::string* error_;
};

std::string* OnnxTest::dir_ = nullptr;
json* OnnxTest::expected_ = nullptr;
std::string* OnnxTest::error_ = new std::string("the model generator did not run");

// A JPEG cut short: libjpeg decodes it only with "Premature end of JPEG file".
std::vector<uint8_t> TruncatedJpeg() {
  std::vector<uint8_t> jpeg = testing::Jpeg(40);
  jpeg.resize(jpeg.size() / 2);
  return jpeg;
}

using OnnxPolicyTest = OnnxTest;
using OnnxAdvantageTest = OnnxTest;
using OnnxBackendTest = OnnxTest;

// ------------------------------------------------------------------------- policy

TEST_F(OnnxPolicyTest, SamplesThroughCreateBackendEqualNumpyWithin1e4) {
  auto config = config::LoadString("seed: " + Expected()["seed"].dump(), "test");
  ASSERT_TRUE(config.ok());
  auto backend = CreateBackend("onnx", *config);
  ASSERT_TRUE(backend.ok()) << backend.status().ToString();
  EXPECT_EQ((*backend)->name(), "onnx");
  auto model = (*backend)->LoadPolicy(Spec("policy.onnx"));
  ASSERT_TRUE(model.ok()) << model.status().ToString();
  std::vector<msg::PolicyRequest> requests;
  for (size_t i = 0; i < Expected()["policy"].size(); ++i) requests.push_back(PolicyCase(i));

  auto results = (*model)->Sample(Pointers(requests));

  ASSERT_EQ(results.size(), requests.size());
  for (size_t i = 0; i < requests.size(); ++i) {
    SCOPED_TRACE("case " + std::to_string(i));
    ExpectChunksNear(results[i], Expected()["policy"][i]["absolute"], requests[i].chunk_length());
  }
}

TEST_F(OnnxPolicyTest, RelativeActionsEqualNumpyComposedWithTheStateWithin1e4) {
  OnnxOptions options = Options();
  options.actions = OnnxOptions::Actions::kRelative;
  auto model = LoadPolicy("policy.onnx", options);
  ASSERT_NE(model, nullptr);
  std::vector<msg::PolicyRequest> requests = {PolicyCase(0), PolicyCase(1)};

  auto results = model->Sample(Pointers(requests));

  for (size_t i = 0; i < requests.size(); ++i) {
    SCOPED_TRACE("case " + std::to_string(i));
    ExpectChunksNear(results[i], Expected()["policy"][i]["relative"], requests[i].chunk_length());
  }
}

TEST_F(OnnxPolicyTest, AllSamplesOfAllRequestsOfABatchComeFromOneForwardPass) {
  auto model = LoadPolicy("policy.onnx", Options());
  ASSERT_NE(model, nullptr);
  std::vector<msg::PolicyRequest> requests;
  uint64_t samples = 0;
  for (size_t i = 0; i < Expected()["policy"].size(); ++i) {
    requests.push_back(PolicyCase(i));
    samples += requests.back().num_samples();
  }

  auto results = model->Sample(Pointers(requests));

  for (const auto& r : results) EXPECT_TRUE(r.ok()) << r.status().ToString();
  const OnnxStats stats = model->stats();
  EXPECT_EQ(stats.calls, 1u);
  EXPECT_EQ(stats.forward_passes, 1u);
  EXPECT_EQ(stats.rows, samples);
}

TEST_F(OnnxPolicyTest, BatchBeyondMaxRowsRunsInPassesOfWholeRequestsWithUnchangedResults) {
  OnnxOptions options = Options();
  options.max_rows = 64;
  auto model = LoadPolicy("policy.onnx", options);
  ASSERT_NE(model, nullptr);
  // Case 1 has N = 10: seven of them are 70 rows, so 6 requests (60 rows) + 1.
  std::vector<msg::PolicyRequest> requests(7, PolicyCase(1));

  auto results = model->Sample(Pointers(requests));

  EXPECT_EQ(model->stats().forward_passes, 2u);
  EXPECT_EQ(model->stats().rows, 70u);
  for (size_t i = 0; i < requests.size(); ++i) {
    SCOPED_TRACE("request " + std::to_string(i));
    ExpectChunksNear(results[i], Expected()["policy"][1]["absolute"], requests[i].chunk_length());
  }
}

TEST_F(OnnxPolicyTest, RepeatedRequestGetsIdenticalSamplesAndItsSamplesDifferFromEachOther) {
  auto model = LoadPolicy("policy.onnx", Options());
  ASSERT_NE(model, nullptr);
  const msg::PolicyRequest request = PolicyCase(1);
  const msg::PolicyRequest* one[] = {&request};

  auto first = model->Sample(one);
  auto second = model->Sample(one);

  ASSERT_TRUE(first[0].ok() && second[0].ok());
  EXPECT_TRUE(*first[0] == *second[0]);
  const auto& chunks = *first[0];
  for (size_t n = 1; n < chunks.size(); ++n) {
    EXPECT_NE(chunks[n].actions()[0].position().x(), chunks[0].actions()[0].position().x())
        << "sample " << n << " equals sample 0";
  }
}

TEST_F(OnnxPolicyTest, ShorterChunkLengthGetsTheFirstActionsAndLongerIsInvalidArgument) {
  auto model = LoadPolicy("policy.onnx", Options());
  ASSERT_NE(model, nullptr);
  const uint32_t t = model->chunk_length();
  ASSERT_EQ(t, Expected()["chunk_length"].get<uint32_t>());
  msg::PolicyRequest shorter = PolicyCase(0);
  shorter.chunk_length(t - 2);
  msg::PolicyRequest longer = PolicyCase(0);
  longer.chunk_length(t + 1);
  const msg::PolicyRequest* batch[] = {&shorter, &longer};

  auto results = model->Sample(batch);

  ExpectChunksNear(results[0], Expected()["policy"][0]["absolute"], t - 2);
  ASSERT_FALSE(results[1].ok());
  EXPECT_EQ(results[1].status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(results[1].status().message().find("produces chunks of " + std::to_string(t)),
            std::string::npos)
      << results[1].status().message();
}

TEST_F(OnnxPolicyTest, CorruptJpegIsInvalidArgumentForItsRequestWhileTheOthersMatchNumpy) {
  auto model = LoadPolicy("policy.onnx", Options());
  ASSERT_NE(model, nullptr);
  std::vector<msg::PolicyRequest> requests = {PolicyCase(0), PolicyCase(1), PolicyCase(2)};
  requests[1].observation().third().encoding("jpeg");
  requests[1].observation().third().data(TruncatedJpeg());

  auto results = model->Sample(Pointers(requests));

  ASSERT_FALSE(results[1].ok());
  EXPECT_EQ(results[1].status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(results[1].status().message().find("observation.third image: corrupt"),
            std::string::npos)
      << results[1].status().message();
  ExpectChunksNear(results[0], Expected()["policy"][0]["absolute"], requests[0].chunk_length());
  ExpectChunksNear(results[2], Expected()["policy"][2]["absolute"], requests[2].chunk_length());
  EXPECT_EQ(model->stats().forward_passes, 1u);
  EXPECT_EQ(model->stats().rows, requests[0].num_samples() + requests[2].num_samples());
}

TEST_F(OnnxPolicyTest, NanOutputIsInternalForItsRequestWhileTheOtherSucceeds) {
  // nan_policy.onnx takes sqrt(state): a negative x position gives NaN for that row only.
  auto model = LoadPolicy("nan_policy.onnx", Options());
  ASSERT_NE(model, nullptr);
  msg::PolicyRequest bad = testing::MakePolicyRequest(60);
  bad.chunk_length(model->chunk_length());
  bad.observation().state().position().x(-0.1);
  msg::PolicyRequest good = testing::MakePolicyRequest(61);  // every state value >= 0
  good.chunk_length(model->chunk_length());
  const msg::PolicyRequest* batch[] = {&bad, &good};

  auto results = model->Sample(batch);

  ASSERT_FALSE(results[0].ok());
  EXPECT_EQ(results[0].status().code(), StatusCode::kInternal);
  EXPECT_NE(results[0].status().message().find("not a finite number"), std::string::npos)
      << results[0].status().message();
  EXPECT_TRUE(results[1].ok()) << results[1].status().ToString();
}

TEST_F(OnnxPolicyTest, OutputQuaternionsAreUnitAndGrippersWithinZeroToOne) {
  auto model = LoadPolicy("policy.onnx", Options());
  ASSERT_NE(model, nullptr);
  msg::PolicyRequest request = testing::MakePolicyRequest(60);  // 224x224 JPEGs, resized
  request.chunk_length(model->chunk_length());
  const msg::PolicyRequest* one[] = {&request};

  auto results = model->Sample(one);

  ASSERT_TRUE(results[0].ok()) << results[0].status().ToString();
  for (const msg::ActionChunk& chunk : *results[0]) {
    for (const msg::ActionPose& p : chunk.actions()) {
      const auto& q = p.orientation();
      EXPECT_NEAR(std::sqrt(q.w() * q.w() + q.x() * q.x() + q.y() * q.y() + q.z() * q.z()), 1.0,
                  1e-12);
      EXPECT_GE(p.gripper(), 0.0);
      EXPECT_LE(p.gripper(), 1.0);
    }
  }
}

TEST_F(OnnxPolicyTest, ConcurrentSampleCallsOnOneModelBothEqualNumpy) {
  auto model = LoadPolicy("policy.onnx", Options());
  ASSERT_NE(model, nullptr);
  const msg::PolicyRequest a = PolicyCase(1);
  const msg::PolicyRequest b = PolicyCase(3);
  std::vector<Result<std::vector<msg::ActionChunk>>> ra, rb;

  std::thread other([&] {
    const msg::PolicyRequest* one[] = {&b};
    for (int i = 0; i < 5; ++i) rb = model->Sample(one);
  });
  const msg::PolicyRequest* one[] = {&a};
  for (int i = 0; i < 5; ++i) ra = model->Sample(one);
  other.join();

  ExpectChunksNear(ra[0], Expected()["policy"][1]["absolute"], a.chunk_length());
  ExpectChunksNear(rb[0], Expected()["policy"][3]["absolute"], b.chunk_length());
  EXPECT_EQ(model->stats().calls, 10u);
}

TEST_F(OnnxPolicyTest, RefusesAMisnamedInputNamingTheExpectedOneAndListingTheModelsInputs) {
  auto model = OnnxPolicyModel::Load(Spec("bad_input_name.onnx"), Options());
  ExpectLoadRefused(model.status(), StatusCode::kInvalidArgument,
                    {"policy model contract", "no input 'wrist'", "float32 [B,3,H,W]",
                     "the model's inputs are image float32 [1,3,32,32]"});
}

TEST_F(OnnxPolicyTest, LoadsAMisnamedInputOnceTheConfigRenamesIt) {
  auto config = config::LoadString("names: {wrist: image}", "test");
  ASSERT_TRUE(config.ok());
  auto backend = CreateBackend("onnx", *config);
  ASSERT_TRUE(backend.ok()) << backend.status().ToString();

  auto model = (*backend)->LoadPolicy(Spec("bad_input_name.onnx"));

  EXPECT_TRUE(model.ok()) << model.status().ToString();
}

TEST_F(OnnxPolicyTest, RefusesAStateOfSevenValuesNamingTheExpectedShape) {
  auto model = OnnxPolicyModel::Load(Spec("bad_state_shape.onnx"), Options());
  ExpectLoadRefused(model.status(), StatusCode::kInvalidArgument,
                    {"input 'state'", "has shape [1,7]", "expected float32 [B,8]"});
}

TEST_F(OnnxPolicyTest, RefusesActionsOfSevenValuesPerStepFoundByTheLoadTimePass) {
  auto model = OnnxPolicyModel::Load(Spec("bad_action_shape.onnx"), Options());
  ExpectLoadRefused(model.status(), StatusCode::kInvalidArgument,
                    {"output 'actions'", "has shape [2,6,7]", "expected [2,T,8]"});
}

TEST_F(OnnxPolicyTest, RefusesAModelWithoutANoiseInput) {
  auto model = OnnxPolicyModel::Load(Spec("bad_no_noise.onnx"), Options());
  ExpectLoadRefused(model.status(), StatusCode::kInvalidArgument,
                    {"no input 'noise'", "standard normal noise"});
}

TEST_F(OnnxPolicyTest, SymbolicBatchAxisOpenCvCannotImportIsRefusedWithTheBatchOneHint) {
  auto model = OnnxPolicyModel::Load(Spec("bad_symbolic_batch.onnx"), Options());
  ExpectLoadRefused(model.status(), StatusCode::kInvalidArgument,
                    {"cannot import it (opset 11)", "export it with batch 1"});
}

TEST_F(OnnxPolicyTest, RefusesAnAdvantageModelAsAPolicy) {
  auto model = OnnxPolicyModel::Load(Spec("advantage.onnx"), Options());
  ExpectLoadRefused(model.status(), StatusCode::kInvalidArgument,
                    {"no input 'wrist'", "earlier_wrist float32 [1,3,32,32]"});
}

TEST_F(OnnxPolicyTest, RefusesAFileWhoseSha256DiffersAsDataLossAndLoadsItWhenItMatches) {
  ModelSpec spec = Spec("policy.onnx");
  spec.sha256 = std::string(64, '0');
  auto refused = OnnxPolicyModel::Load(spec, Options());
  ExpectLoadRefused(refused.status(), StatusCode::kDataLoss,
                    {"SHA-256", "the announcement says " + spec.sha256});

  auto actual = Sha256File(spec.uri);
  ASSERT_TRUE(actual.ok());
  spec.sha256 = *actual;
  auto loaded = OnnxPolicyModel::Load(spec, Options());
  EXPECT_TRUE(loaded.ok()) << loaded.status().ToString();
}

TEST_F(OnnxPolicyTest, MissingFileIsNotFoundAndNonOnnxBytesAreDataLoss) {
  auto missing = OnnxPolicyModel::Load(Spec("no-such-model.onnx"), Options());
  ExpectLoadRefused(missing.status(), StatusCode::kNotFound, {"no-such-model.onnx"});

  // A PNG is not a protobuf ModelProto.
  auto not_onnx = OnnxPolicyModel::Load(Spec("frame0.png"), Options());
  ExpectLoadRefused(not_onnx.status(), StatusCode::kDataLoss, {"not an ONNX model"});
}

TEST_F(OnnxPolicyTest, FileCutInHalfIsDataLoss) {
  auto bytes = ReadFileBytes(Path("policy.onnx"), 1 << 20);
  ASSERT_TRUE(bytes.ok());
  std::ofstream(Path("half.onnx"), std::ios::binary) << bytes->substr(0, bytes->size() / 2);

  auto model = OnnxPolicyModel::Load(Spec("half.onnx"), Options());

  ExpectLoadRefused(model.status(), StatusCode::kDataLoss, {"malformed protobuf"});
}

// ------------------------------------------------------------------------- advantage

TEST_F(OnnxAdvantageTest, ScoresOfABatchEqualNumpyWithin1e4FromOneForwardPass) {
  auto model = LoadAdvantage("advantage.onnx");
  ASSERT_NE(model, nullptr);
  std::vector<msg::AdvantageRequest> requests;
  for (size_t i = 0; i < Expected()["advantage"].size(); ++i) requests.push_back(AdvantageCase(i));

  auto results = model->Score(Pointers(requests));

  ASSERT_EQ(results.size(), requests.size());
  for (size_t i = 0; i < requests.size(); ++i) {
    ASSERT_TRUE(results[i].ok()) << results[i].status().ToString();
    EXPECT_NEAR(*results[i], Expected()["advantage"][i]["advantage"].get<double>(), kTolerance)
        << "case " << i;
  }
  EXPECT_EQ(model->stats().forward_passes, 1u);
  EXPECT_EQ(model->stats().rows, requests.size());
}

TEST_F(OnnxAdvantageTest, CorruptJpegIsInvalidArgumentForItsRequestWhileTheOthersMatchNumpy) {
  auto model = LoadAdvantage("advantage.onnx");
  ASSERT_NE(model, nullptr);
  std::vector<msg::AdvantageRequest> requests = {AdvantageCase(0), AdvantageCase(1),
                                                 AdvantageCase(2)};
  requests[1].earlier().wrist().encoding("jpeg");
  requests[1].earlier().wrist().data(TruncatedJpeg());

  auto results = model->Score(Pointers(requests));

  ASSERT_FALSE(results[1].ok());
  EXPECT_EQ(results[1].status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(results[1].status().message().find("earlier.wrist image: corrupt"), std::string::npos)
      << results[1].status().message();
  for (size_t i : {0u, 2u}) {
    ASSERT_TRUE(results[i].ok()) << results[i].status().ToString();
    EXPECT_NEAR(*results[i], Expected()["advantage"][i]["advantage"].get<double>(), kTolerance);
  }
}

TEST_F(OnnxAdvantageTest, NanScoreIsInternalForItsRequestWhileTheOtherSucceeds) {
  // nan_advantage.onnx takes sqrt(current_state): a negative entry gives NaN for that row.
  auto model = LoadAdvantage("nan_advantage.onnx");
  ASSERT_NE(model, nullptr);
  msg::AdvantageRequest bad = testing::MakeAdvantageRequest(100);
  bad.current().state().position().y(-0.2);
  const msg::AdvantageRequest good = testing::MakeAdvantageRequest(101);
  const msg::AdvantageRequest* batch[] = {&bad, &good};

  auto results = model->Score(batch);

  ASSERT_FALSE(results[0].ok());
  EXPECT_EQ(results[0].status().code(), StatusCode::kInternal);
  EXPECT_NE(results[0].status().message().find("not a finite number"), std::string::npos)
      << results[0].status().message();
  EXPECT_TRUE(results[1].ok()) << results[1].status().ToString();
}

TEST_F(OnnxAdvantageTest, RefusesAModelWithoutAnAdvantageOutputListingItsOutputs) {
  auto model = OnnxAdvantageScorer::Load(Spec("bad_advantage_output.onnx"), Options());
  ExpectLoadRefused(model.status(), StatusCode::kInvalidArgument,
                    {"advantage model contract", "no output 'advantage'",
                     "the model's outputs are score float32 [1,1]"});
}

TEST_F(OnnxAdvantageTest, RefusesAPolicyModelAsAnAdvantageModel) {
  auto model = OnnxAdvantageScorer::Load(Spec("policy.onnx"), Options());
  ExpectLoadRefused(model.status(), StatusCode::kInvalidArgument, {"no input 'earlier_wrist'"});
}

// ------------------------------------------------------------------------- config

TEST_F(OnnxBackendTest, IsListedByBackendNames) {
  const std::vector<std::string> names = BackendNames();
  EXPECT_NE(std::find(names.begin(), names.end(), "onnx"), names.end());
}

TEST_F(OnnxBackendTest, ConfigRefusesUnknownKeysUnknownActionsSmallMaxRowsAndEmptyNames) {
  const std::pair<const char*, const char*> cases[] = {
      {"sede: 1", "sede"},
      {"actions: delta", "must be absolute or relative, got 'delta'"},
      {"max_rows: 10", "max_rows (line 1) must be 64..4096"},
      {"names: {wrist: ''}", "names.wrist (line 1) must not be empty"},
      {"names: {camera: x}", "camera"},
  };
  for (const auto& [text, words] : cases) {
    auto config = config::LoadString(text, "test");
    ASSERT_TRUE(config.ok()) << text;
    auto backend = CreateBackend("onnx", *config);
    ASSERT_FALSE(backend.ok()) << "accepted: " << text;
    EXPECT_EQ(backend.status().code(), StatusCode::kInvalidArgument);
    EXPECT_NE(backend.status().message().find(words), std::string::npos)
        << text << " -> " << backend.status().message();
  }
}

}  // namespace
}  // namespace hilumi::inference
