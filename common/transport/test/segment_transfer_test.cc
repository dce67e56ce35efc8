// Segment transfer on every transport (inproc, both vendors, both mixed
// pairs): byte-identical delivery, idempotency, rejection, restarts of either
// side mid-transfer, and the accounting of bad chunks. Side A sends (a
// station), side B receives (the coordinator). Domains 170..219.
#include "hilumi/transport/segment_transfer.h"

#include <gtest/gtest.h>

#include <atomic>
#include <filesystem>
#include <fstream>
#include <future>
#include <map>
#include <mutex>
#include <random>
#include <set>
#include <sstream>
#include <thread>
#include <utility>

#include "hilumi/transport/crc32c.h"
#include "hilumi/transport/inproc.h"
#include "hilumi/transport/request_reply.h"
#include "hilumi/transport/topics.h"
#include "test_util.h"

namespace hilumi::transport {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using testing::WaitFor;

struct Combo {
  Vendor a;  // sender
  Vendor b;  // receiver
  uint32_t domain_base;
};

std::string ComboName(const ::testing::TestParamInfo<Combo>& info) {
  return std::string(VendorName(info.param.a)) + "_to_" + std::string(VendorName(info.param.b));
}

std::string ReadAll(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

void WriteRandom(const std::string& path, size_t size, uint32_t seed) {
  std::mt19937 rng(seed);
  std::string bytes(size, '\0');
  for (char& c : bytes) c = static_cast<char>(rng());
  std::ofstream(path, std::ios::binary) << bytes;
}

class SegmentTransferTest : public ::testing::TestWithParam<Combo> {
 protected:
  void SetUp() override {
    std::string test = ::testing::UnitTest::GetInstance()->current_test_info()->name();
    for (char& c : test) c = c == '/' ? '_' : c;
    root_ = fs::temp_directory_path() / ("hilumi-seg-" + std::to_string(::getpid()) + "-" + test);
    fs::remove_all(root_);
    fs::create_directories(root_ / "out");
    fs::create_directories(root_ / "store");
  }
  void TearDown() override { fs::remove_all(root_); }

  std::unique_ptr<Participant> Join(Vendor vendor, uint32_t offset, const std::string& name) {
    ParticipantOptions o;
    o.vendor = vendor;
    o.domain_id = GetParam().domain_base + offset;
    o.name = name;
    o.bus = bus_;
    auto p = Participant::Create(o);
    EXPECT_TRUE(p.ok()) << p.status().ToString();
    return p.ok() ? std::move(p).value() : nullptr;
  }

  // A receiver that links each segment into store/ and counts its handling.
  std::unique_ptr<SegmentReceiver> Receiver(Participant& p, uint32_t frames = 42) {
    SegmentReceiver::Options o;
    o.dir = (root_ / "receiver").string();
    auto r = SegmentReceiver::Create(
        p, o, [this, frames](const msg::SegmentManifest& m, const std::string& path) {
          std::lock_guard<std::mutex> lock(mu_);
          ++handled_[m.segment_id()];
          const fs::path to = root_ / "store" / SanitizedName(m.segment_id());
          std::error_code ec;
          fs::create_hard_link(path, to, ec);
          if (ec) return Result<uint32_t>(InternalError("link: " + ec.message()));
          return Result<uint32_t>(frames);
        });
    EXPECT_TRUE(r.ok()) << r.status().ToString();
    return r.ok() ? std::move(r).value() : nullptr;
  }

  static std::unique_ptr<SegmentSender> Sender(Participant& p, uint32_t chunk = 64 * 1024) {
    SegmentSender::Options o;
    o.chunk_size = chunk;
    o.manifest_every = 300ms;
    o.resend_after = 300ms;
    auto s = SegmentSender::Create(p, o);
    EXPECT_TRUE(s.ok()) << s.status().ToString();
    return s.ok() ? std::move(s).value() : nullptr;
  }

  static std::string SanitizedName(const std::string& id) {
    std::string n = id;
    for (char& c : n) c = c == '/' ? '_' : c;
    return n;
  }

  static msg::SegmentManifest Manifest(const std::string& id) {
    msg::SegmentManifest m;
    m.segment_id(id);
    m.site("lab-a");
    m.station("st-1");
    m.frame_count(100);
    return m;
  }

  // Sends and waits for the final outcome.
  static Result<msg::SegmentAck> SendAndWait(SegmentSender& sender, const std::string& id,
                                             const std::string& path,
                                             std::chrono::seconds timeout = 30s) {
    auto done = std::make_shared<std::promise<Result<msg::SegmentAck>>>();
    auto future = done->get_future();
    Status sent = sender.Send(Manifest(id), path,
                              [done](Result<msg::SegmentAck> r) { done->set_value(std::move(r)); });
    if (!sent.ok()) return sent;
    if (future.wait_for(timeout) != std::future_status::ready) {
      return DeadlineExceededError("no outcome in time");
    }
    return future.get();
  }

  int Handled(const std::string& id) {
    std::lock_guard<std::mutex> lock(mu_);
    return handled_[id];
  }

  std::shared_ptr<InProcessBus> bus_ = std::make_shared<InProcessBus>();
  fs::path root_;
  std::mutex mu_;
  std::map<std::string, int> handled_;
};

TEST_P(SegmentTransferTest, SegmentArrivesByteIdenticalAndIsCountedOnce) {
  auto a = Join(GetParam().a, 0, "station"), b = Join(GetParam().b, 0, "coordinator");
  auto receiver = Receiver(*b);
  auto sender = Sender(*a);
  const std::string file = (root_ / "out" / "seg.hdf5").string();
  WriteRandom(file, 1000 * 1000 + 123, 1);  // 16 chunks, the last one short
  auto ack = SendAndWait(*sender, "lab-a/st-1/ep-1/0", file);
  ASSERT_TRUE(ack.ok()) << ack.status().ToString();
  EXPECT_EQ(ack->code(), msg::ACK_STORED);
  EXPECT_EQ(ack->frames_counted(), 42u);
  EXPECT_EQ(ReadAll((root_ / "store" / "lab-a_st-1_ep-1_0").string()), ReadAll(file));
  EXPECT_EQ(Handled("lab-a/st-1/ep-1/0"), 1);
  EXPECT_EQ(sender->stats().chunks_sent, 16u);
  EXPECT_EQ(receiver->stats().chunks_corrupt, 0u);
  // Nothing of the upload is left behind.
  EXPECT_TRUE(fs::is_empty(root_ / "receiver" / "partial"));
}

TEST_P(SegmentTransferTest, SameIdAndChecksumIsAcknowledgedAgainWithoutItsBytes) {
  auto a = Join(GetParam().a, 1, "station"), b = Join(GetParam().b, 1, "coordinator");
  auto receiver = Receiver(*b);
  auto sender = Sender(*a);
  const std::string file = (root_ / "out" / "seg").string();
  WriteRandom(file, 300000, 2);
  ASSERT_TRUE(SendAndWait(*sender, "s/1", file).ok());
  const uint64_t chunks = sender->stats().chunks_sent;
  auto again = SendAndWait(*sender, "s/1", file);
  ASSERT_TRUE(again.ok()) << again.status().ToString();
  EXPECT_EQ(again->code(), msg::ACK_STORED);
  EXPECT_EQ(again->frames_counted(), 42u);
  EXPECT_EQ(sender->stats().chunks_sent, chunks);
  EXPECT_EQ(Handled("s/1"), 1);
}

TEST_P(SegmentTransferTest, SameIdWithOtherChecksumIsRejectedLoudly) {
  auto a = Join(GetParam().a, 2, "station"), b = Join(GetParam().b, 2, "coordinator");
  auto receiver = Receiver(*b);
  auto sender = Sender(*a);
  const std::string file = (root_ / "out" / "seg").string();
  WriteRandom(file, 200000, 3);
  ASSERT_TRUE(SendAndWait(*sender, "s/2", file).ok());
  WriteRandom(file, 200000, 4);  // other content, same id
  auto again = SendAndWait(*sender, "s/2", file);
  ASSERT_TRUE(again.ok()) << again.status().ToString();  // the receiver's verdict, as its ack
  EXPECT_EQ(again->code(), msg::ACK_REJECTED);
  EXPECT_NE(again->error().find("already stored with SHA-256"), std::string::npos)
      << again->error();
  EXPECT_EQ(sender->stats().rejected, 1u);
  EXPECT_EQ(Handled("s/2"), 1);
}

TEST_P(SegmentTransferTest, ReceiverRestartMidTransferResumesFromItsJournal) {
  auto a = Join(GetParam().a, 3, "station"), b = Join(GetParam().b, 3, "coordinator");
  auto receiver = Receiver(*b);
  auto sender = Sender(*a);
  const std::string file = (root_ / "out" / "big").string();
  WriteRandom(file, 8 << 20, 5);  // 128 chunks
  auto done = std::make_shared<std::promise<Result<msg::SegmentAck>>>();
  ASSERT_TRUE(sender
                  ->Send(Manifest("s/3"), file,
                         [done](Result<msg::SegmentAck> r) { done->set_value(std::move(r)); })
                  .ok());
  ASSERT_TRUE(WaitFor([&] { return receiver->stats().chunks_stored >= 20; }, 20s));
  receiver.reset();  // the coordinator goes away mid-transfer...
  b.reset();
  const uint64_t sent_before = sender->stats().chunks_sent;
  std::this_thread::sleep_for(200ms);
  b = Join(GetParam().b, 3, "coordinator");  // ...and comes back with its directory
  receiver = Receiver(*b);
  auto future = done->get_future();
  ASSERT_EQ(future.wait_for(60s), std::future_status::ready)
      << "sender: " << sender->DebugState() << " stored by the new receiver "
      << receiver->stats().chunks_stored << ", acks sent " << receiver->stats().acks_sent;
  auto ack = future.get();
  ASSERT_TRUE(ack.ok()) << ack.status().ToString();
  EXPECT_EQ(ack->code(), msg::ACK_STORED);
  EXPECT_EQ(ReadAll((root_ / "store" / "s_3").string()), ReadAll(file));
  EXPECT_EQ(Handled("s/3"), 1);
  // The new receiver did not need every chunk again: the journal held some.
  EXPECT_LT(receiver->stats().chunks_stored, 128u);
  EXPECT_GE(sent_before, 20u);
}

TEST_P(SegmentTransferTest, SenderRestartSendsOnlyWhatIsMissing) {
  auto a = Join(GetParam().a, 4, "station"), b = Join(GetParam().b, 4, "coordinator");
  auto receiver = Receiver(*b);
  auto sender = Sender(*a);
  const std::string file = (root_ / "out" / "big").string();
  WriteRandom(file, 8 << 20, 6);  // 128 chunks
  std::promise<StatusCode> first;
  ASSERT_TRUE(sender
                  ->Send(Manifest("s/4"), file,
                         [&](Result<msg::SegmentAck> r) { first.set_value(r.status().code()); })
                  .ok());
  ASSERT_TRUE(WaitFor([&] { return receiver->stats().chunks_stored >= 20; }, 20s));
  sender.reset();  // the station process goes away mid-transfer
  a.reset();
  EXPECT_EQ(first.get_future().get(), StatusCode::kUnavailable);
  const uint64_t held = receiver->stats().chunks_stored;
  a = Join(GetParam().a, 4, "station");  // a new process: another incarnation
  sender = Sender(*a);
  auto ack = SendAndWait(*sender, "s/4", file, 60s);
  ASSERT_TRUE(ack.ok()) << ack.status().ToString();
  EXPECT_EQ(ack->code(), msg::ACK_STORED);
  EXPECT_EQ(ReadAll((root_ / "store" / "s_4").string()), ReadAll(file));
  EXPECT_EQ(Handled("s/4"), 1);
  EXPECT_LE(sender->stats().chunks_sent, 128u - held);
}

TEST_P(SegmentTransferTest, ManySegmentsAtOnceAreEachStoredOnce) {
  auto a = Join(GetParam().a, 5, "station"), b = Join(GetParam().b, 5, "coordinator");
  auto receiver = Receiver(*b);
  auto sender = Sender(*a, 16 * 1024);
  std::vector<std::shared_future<Result<msg::SegmentAck>>> results;
  for (int i = 0; i < 8; ++i) {
    const std::string file = (root_ / "out" / ("f" + std::to_string(i))).string();
    WriteRandom(file, 100000 + i * 7919, 10 + i);
    auto done = std::make_shared<std::promise<Result<msg::SegmentAck>>>();
    results.push_back(done->get_future().share());
    ASSERT_TRUE(sender
                    ->Send(Manifest("m/" + std::to_string(i)), file,
                           [done](Result<msg::SegmentAck> r) { done->set_value(std::move(r)); })
                    .ok());
  }
  for (int i = 0; i < 8; ++i) {
    ASSERT_EQ(results[i].wait_for(60s), std::future_status::ready);
    EXPECT_TRUE(results[i].get().ok()) << results[i].get().status().ToString();
    EXPECT_EQ(Handled("m/" + std::to_string(i)), 1);
    EXPECT_EQ(ReadAll((root_ / "store" / ("m_" + std::to_string(i))).string()),
              ReadAll((root_ / "out" / ("f" + std::to_string(i))).string()));
  }
}

TEST_P(SegmentTransferTest, EmptySegmentIsStored) {
  auto a = Join(GetParam().a, 6, "station"), b = Join(GetParam().b, 6, "coordinator");
  auto receiver = Receiver(*b, 0);
  auto sender = Sender(*a);
  const std::string file = (root_ / "out" / "empty").string();
  WriteRandom(file, 0, 7);
  auto ack = SendAndWait(*sender, "s/empty", file);
  ASSERT_TRUE(ack.ok()) << ack.status().ToString();
  EXPECT_EQ(ack->code(), msg::ACK_STORED);
}

// A foreign writer that sends a manifest, a chunk with a wrong CRC-32C and a
// chunk of a segment nobody announced: both chunks are counted, neither is
// stored, and the manifest's own inconsistency is answered ACK_REJECTED.
TEST_P(SegmentTransferTest, BadChunksAndManifestsAreCountedAndRejected) {
  auto a = Join(GetParam().a, 7, "foreign"), b = Join(GetParam().b, 7, "coordinator");
  auto receiver = Receiver(*b);
  const std::string reply_to = ReplyPartition(a->incarnation());
  std::mutex mu;
  std::vector<msg::SegmentAck> acks;
  auto ack_sub = a->CreateSubscriber<msg::SegmentAck>(
      SpecFor<msg::SegmentAck>(topics::kSegmentAck, {reply_to}),
      {.on_sample = [&](const msg::SegmentAck& ack, const SampleInfo&) {
        std::lock_guard<std::mutex> lock(mu);
        if (!ack.segment_id().empty()) acks.push_back(ack);
      }});
  const std::vector<std::string> to = {ServerPartition("coordinator")};
  auto manifests = a->CreatePublisher<msg::SegmentManifest>(
      SpecFor<msg::SegmentManifest>(topics::kSegmentManifest, to));
  auto chunks =
      a->CreatePublisher<msg::SegmentChunk>(SpecFor<msg::SegmentChunk>(topics::kSegmentChunk, to));
  ASSERT_TRUE(ack_sub.ok() && manifests.ok() && chunks.ok());
  ASSERT_TRUE(WaitFor(
      [&] { return (*manifests)->MatchedReaders() == 1 && (*chunks)->MatchedReaders() == 1; }));
  // A plain writer has no probe handshake, and a volatile reader that has not
  // yet discovered it drops what it writes: publish again, as a real sender
  // does, until the receiver shows it has seen the sample.
  const auto publish_until = [&](auto& writer, const auto& sample, auto seen) {
    for (int i = 0; i < 100 && !seen(); ++i) {
      if (!writer->Publish(sample).ok()) return false;
      if (WaitFor(seen, 200ms)) return true;
    }
    return seen();
  };
  const auto acked = [&](const std::string& id) {
    std::lock_guard<std::mutex> lock(mu);
    for (const auto& ack : acks) {
      if (ack.segment_id() == id) return true;
    }
    return false;
  };

  msg::SegmentManifest good = Manifest("bad/1");
  good.byte_size(4096);
  good.chunk_size(4096);
  good.chunk_count(1);
  good.sha256(std::string(64, 'a'));
  good.reply_to(reply_to);
  ASSERT_TRUE(publish_until(*manifests, good, [&] { return acked("bad/1"); }));
  msg::SegmentChunk chunk;
  chunk.segment_id("bad/1");
  chunk.index(0);
  chunk.data(std::vector<uint8_t>(4096, 7));
  chunk.crc32c(Crc32c(chunk.data()) ^ 1);  // wrong
  ASSERT_TRUE(publish_until(*chunks, chunk, [&] { return receiver->stats().chunks_corrupt > 0; }));
  chunk.segment_id("never/announced");
  chunk.crc32c(Crc32c(chunk.data()));
  ASSERT_TRUE(publish_until(*chunks, chunk, [&] { return receiver->stats().chunks_unknown > 0; }));
  EXPECT_EQ(receiver->stats().chunks_stored, 0u);

  msg::SegmentManifest lying = Manifest("bad/2");
  lying.byte_size(1 << 20);
  lying.chunk_size(4096);
  lying.chunk_count(3);  // 256 are needed
  lying.sha256(std::string(64, 'b'));
  lying.reply_to(reply_to);
  ASSERT_TRUE(publish_until(*manifests, lying, [&] { return acked("bad/2"); }));
  std::lock_guard<std::mutex> lock(mu);
  for (const auto& ack : acks) {
    if (ack.segment_id() != "bad/2") continue;
    EXPECT_EQ(ack.code(), msg::ACK_REJECTED);
    EXPECT_NE(ack.error().find("inconsistent"), std::string::npos) << ack.error();
  }
}

// A kill during the append of a stored.index line leaves it torn. The next
// receiver cuts the torn tail, still answers what the whole lines record
// (without a chunk sent or the handler run again), and records new segments
// on lines of their own.
TEST_P(SegmentTransferTest, TornIndexLineIsCutAndLaterRecordsStayWhole) {
  auto a = Join(GetParam().a, 8, "station"), b = Join(GetParam().b, 8, "coordinator");
  const std::string file_a = (root_ / "out" / "a").string(),
                    file_b = (root_ / "out" / "b").string();
  WriteRandom(file_a, 300000, 21);
  WriteRandom(file_b, 200000, 22);
  const std::string index = (root_ / "receiver" / "stored.index").string();
  {
    auto receiver = Receiver(*b);
    auto sender = Sender(*a);
    auto ack = SendAndWait(*sender, "t/a", file_a);
    ASSERT_TRUE(ack.ok()) << ack.status().ToString();
  }
  std::ofstream(index, std::ios::app) << std::string(64, 'c') << " 7 t/t";  // torn: no newline
  auto receiver = Receiver(*b);
  auto sender = Sender(*a);
  auto again = SendAndWait(*sender, "t/a", file_a);
  ASSERT_TRUE(again.ok()) << again.status().ToString();
  EXPECT_EQ(again->code(), msg::ACK_STORED);
  EXPECT_EQ(again->frames_counted(), 42u);
  EXPECT_EQ(sender->stats().chunks_sent, 0u);
  EXPECT_EQ(Handled("t/a"), 1);
  auto ack_b = SendAndWait(*sender, "t/b", file_b);
  ASSERT_TRUE(ack_b.ok()) << ack_b.status().ToString();
  std::istringstream lines(ReadAll(index));
  std::vector<std::string> ids;
  for (std::string line; std::getline(lines, line);) {
    std::istringstream fields(line);
    std::string sha, frames, id, extra;
    fields >> sha >> frames >> id;
    EXPECT_EQ(sha.size(), 64u) << line;
    EXPECT_FALSE(fields >> extra) << line;
    ids.push_back(id);
  }
  EXPECT_EQ(ids, (std::vector<std::string>{"t/a", "t/b"}));
}

TEST(SegmentReceiverTest, MalformedIndexLineIsRefusedAtCreate) {
  const fs::path dir =
      fs::temp_directory_path() / ("hilumi-seg-index-" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  std::ofstream(dir / "stored.index") << "not-a-sha 1 x/y\n";
  ParticipantOptions o;
  o.vendor = Vendor::kInProcess;
  o.bus = std::make_shared<InProcessBus>();
  auto p = Participant::Create(o);
  ASSERT_TRUE(p.ok());
  auto r = SegmentReceiver::Create(
      **p, {.dir = dir.string()},
      [](const msg::SegmentManifest&, const std::string&) { return Result<uint32_t>(0u); });
  EXPECT_EQ(r.status().code(), StatusCode::kDataLoss);
  EXPECT_NE(r.status().message().find("malformed line"), std::string::npos)
      << r.status().ToString();
  fs::remove_all(dir);
}

TEST(SegmentSenderTest, RefusesBadOptionsAndIds) {
  ParticipantOptions o;
  o.vendor = Vendor::kInProcess;
  o.bus = std::make_shared<InProcessBus>();
  auto p = Participant::Create(o);
  ASSERT_TRUE(p.ok());
  EXPECT_EQ(SegmentSender::Create(**p, {.chunk_size = 100}).status().code(),
            StatusCode::kInvalidArgument);
  EXPECT_EQ(SegmentSender::Create(**p, {.window = 60}).status().code(),
            StatusCode::kInvalidArgument);
  auto sender = SegmentSender::Create(**p, {});
  ASSERT_TRUE(sender.ok());
  msg::SegmentManifest m;
  m.segment_id("../etc/passwd");
  EXPECT_EQ((*sender)->Send(m, "/dev/null", [](Result<msg::SegmentAck>) {}).code(),
            StatusCode::kInvalidArgument);
  // A file that does not exist ends in one NOT_FOUND callback.
  std::promise<StatusCode> code;
  m.segment_id("ok/1");
  ASSERT_TRUE((*sender)
                  ->Send(m, "/nonexistent/segment",
                         [&](Result<msg::SegmentAck> r) { code.set_value(r.status().code()); })
                  .ok());
  EXPECT_EQ(code.get_future().get(), StatusCode::kNotFound);
}

TEST(Crc32cTest, MatchesTheStandardCheckValueAndTheTable) {
  const std::string check = "123456789";
  const std::span<const uint8_t> bytes(reinterpret_cast<const uint8_t*>(check.data()),
                                       check.size());
  EXPECT_EQ(Crc32c(bytes), 0xE3069283u);
  EXPECT_EQ(Crc32cPortable(bytes), 0xE3069283u);
  std::mt19937 rng(1);
  for (size_t n : {0, 1, 7, 8, 9, 63, 64, 1000, 65536}) {
    std::vector<uint8_t> data(n);
    for (auto& x : data) x = static_cast<uint8_t>(rng());
    EXPECT_EQ(Crc32c(data), Crc32cPortable(data)) << n;
    const size_t half = n / 2;
    EXPECT_EQ(Crc32c(std::span<const uint8_t>(data).subspan(half),
                     Crc32c(std::span<const uint8_t>(data).first(half))),
              Crc32c(data));
  }
}

// A chunk whose publish fails (as Fast DDS 2.9 does for about 1 bulk write
// in 64) is sent again soon, not after resend_after: here resend_after and
// manifest_every are 20 s, so a transfer that waited for either could not
// finish inside 8 s. The failed chunk is the last one (whether the resend
// then starts from the receiver's next commit ack or from the sender's own
// timer depends on timing; this test does not tell the two apart).
class SegmentPublishFaultTest : public SegmentTransferTest {};

TEST_P(SegmentPublishFaultTest, AFailedChunkPublishIsSentAgainWithoutWaitingResendAfter) {
  auto a = Join(GetParam().a, 0, "station"), b = Join(GetParam().b, 0, "coordinator");
  auto receiver = Receiver(*b);
  SegmentSender::Options o;
  o.manifest_every = 20s;
  o.resend_after = 20s;
  auto sender = SegmentSender::Create(*a, o);
  ASSERT_TRUE(sender.ok()) << sender.status().ToString();
  // A first segment makes the chunk writer ready (probed), so that the
  // failure below hits a write the sender makes itself, not one replayed
  // from the queue of a writer still being matched.
  const std::string first = (root_ / "out" / "first.hdf5").string();
  WriteRandom(first, 1000, 6);
  ASSERT_TRUE(SendAndWait(**sender, "lab-a/st-1/ep-8/0", first).ok());
  const SegmentSender::Stats before = (*sender)->stats();
  const std::string file = (root_ / "out" / "seg.hdf5").string();
  WriteRandom(file, 1000 * 1000, 7);                                       // 16 chunks
  bus_->FailWrites(topics::kSegmentChunk.name, /*skip=*/15, /*count=*/1);  // the 16th, last
  const auto start = std::chrono::steady_clock::now();
  auto ack = SendAndWait(**sender, "lab-a/st-1/ep-9/0", file, 8s);
  const auto took = std::chrono::steady_clock::now() - start;
  ASSERT_TRUE(ack.ok()) << ack.status().ToString();
  EXPECT_EQ(ack->code(), msg::ACK_STORED);
  EXPECT_LT(took, 8s);
  EXPECT_EQ(ReadAll((root_ / "store" / "lab-a_st-1_ep-9_0").string()), ReadAll(file));
  const SegmentSender::Stats stats = (*sender)->stats();
  EXPECT_EQ(stats.publish_errors - before.publish_errors, 1u);
  EXPECT_EQ(stats.chunks_sent - before.chunks_sent, 16u);
  EXPECT_EQ(stats.chunks_resent - before.chunks_resent, 1u);
  EXPECT_EQ(Handled("lab-a/st-1/ep-9/0"), 1);
}

// A handler that answers UNAVAILABLE ("not now") keeps the segment: the
// sender is not told it was rejected, and its next announcement runs the
// handler again, which now stores it.
TEST_P(SegmentPublishFaultTest, AHandlerThatSaysUnavailableIsAskedAgainAndTheSegmentIsStored) {
  auto a = Join(GetParam().a, 0, "station"), b = Join(GetParam().b, 0, "coordinator");
  std::atomic<int> calls{0};
  SegmentReceiver::Options ro;
  ro.dir = (root_ / "receiver").string();
  auto receiver = SegmentReceiver::Create(
      *b, ro, [&](const msg::SegmentManifest&, const std::string& path) -> Result<uint32_t> {
        if (calls.fetch_add(1) == 0) return UnavailableError("the checker would not start");
        std::error_code ec;
        fs::create_hard_link(path, root_ / "store" / "kept", ec);
        if (ec) return InternalError("link: " + ec.message());
        return 7u;
      });
  ASSERT_TRUE(receiver.ok()) << receiver.status().ToString();
  auto sender = Sender(*a);
  const std::string file = (root_ / "out" / "seg.hdf5").string();
  WriteRandom(file, 200 * 1000, 8);
  auto ack = SendAndWait(*sender, "lab-a/st-1/ep-7/0", file, 10s);
  ASSERT_TRUE(ack.ok()) << ack.status().ToString();
  EXPECT_EQ(ack->code(), msg::ACK_STORED);
  EXPECT_EQ(ack->frames_counted(), 7u);
  EXPECT_EQ(calls.load(), 2);
  EXPECT_EQ(ReadAll((root_ / "store" / "kept").string()), ReadAll(file));
  const SegmentReceiver::Stats stats = (*receiver)->stats();
  EXPECT_EQ(stats.segments_deferred, 1u);
  EXPECT_EQ(stats.segments_rejected, 0u);
  EXPECT_EQ(stats.segments_stored, 1u);
}

// With handler threads, the worker goes on receiving while a handler runs: a
// segment whose handler blocks does not hold up another one, which is stored
// first; the blocked one is handled once (its announcements meanwhile are
// answered, not handled again) and stored when its handler returns. The same
// "not now" answer as above keeps a segment here too.
TEST_P(SegmentPublishFaultTest, WithHandlerThreadsOneSegmentsSlowHandlerDoesNotHoldUpAnother) {
  auto a = Join(GetParam().a, 0, "station"), b = Join(GetParam().b, 0, "coordinator");
  std::promise<void> release;
  std::shared_future<void> released = release.get_future().share();
  std::mutex mu;
  std::map<std::string, int> calls;
  SegmentReceiver::Options ro;
  ro.dir = (root_ / "receiver").string();
  ro.handler_threads = 2;
  auto receiver = SegmentReceiver::Create(
      *b, ro, [&](const msg::SegmentManifest& m, const std::string& path) -> Result<uint32_t> {
        int n = 0;
        {
          std::lock_guard<std::mutex> lock(mu);
          n = ++calls[m.segment_id()];
        }
        if (m.segment_id() == "lab-a/st-1/slow/0") {
          if (released.wait_for(20s) != std::future_status::ready) {
            return InternalError("never released");
          }
        }
        if (m.segment_id() == "lab-a/st-1/later/0" && n == 1) {
          return UnavailableError("the checker would not start");
        }
        std::error_code ec;
        fs::create_hard_link(path, root_ / "store" / SanitizedName(m.segment_id()), ec);
        if (ec) return InternalError("link: " + ec.message());
        return 5u;
      });
  ASSERT_TRUE(receiver.ok()) << receiver.status().ToString();
  auto sender = Sender(*a);  // announces every 300 ms
  const std::string slow = (root_ / "out" / "slow.hdf5").string();
  const std::string fast = (root_ / "out" / "fast.hdf5").string();
  const std::string later = (root_ / "out" / "later.hdf5").string();
  WriteRandom(slow, 300 * 1000, 11);
  WriteRandom(fast, 300 * 1000, 12);
  WriteRandom(later, 100 * 1000, 13);
  auto slow_done = std::make_shared<std::promise<Result<msg::SegmentAck>>>();
  auto slow_ack = slow_done->get_future();
  ASSERT_TRUE(sender
                  ->Send(Manifest("lab-a/st-1/slow/0"), slow,
                         [slow_done](Result<msg::SegmentAck> r) { slow_done->set_value(r); })
                  .ok());
  // Its handler runs (and blocks) before the other segment is sent.
  const auto until = std::chrono::steady_clock::now() + 10s;
  while (std::chrono::steady_clock::now() < until) {
    {
      std::lock_guard<std::mutex> lock(mu);
      if (calls["lab-a/st-1/slow/0"] == 1) break;
    }
    std::this_thread::sleep_for(5ms);
  }
  {
    std::lock_guard<std::mutex> lock(mu);
    ASSERT_EQ(calls["lab-a/st-1/slow/0"], 1);
  }
  auto fast_ack = SendAndWait(*sender, "lab-a/st-1/fast/0", fast, 10s);
  ASSERT_TRUE(fast_ack.ok()) << fast_ack.status().ToString();
  EXPECT_EQ(fast_ack->code(), msg::ACK_STORED);
  // Announced at least 3 more times while its handler is blocked.
  std::this_thread::sleep_for(1200ms);
  EXPECT_EQ(slow_ack.wait_for(0s), std::future_status::timeout) << "answered while blocked";
  release.set_value();
  ASSERT_EQ(slow_ack.wait_for(15s), std::future_status::ready);
  auto slow_result = slow_ack.get();
  ASSERT_TRUE(slow_result.ok()) << slow_result.status().ToString();
  EXPECT_EQ(slow_result->code(), msg::ACK_STORED);
  EXPECT_EQ(slow_result->frames_counted(), 5u);
  auto later_ack = SendAndWait(*sender, "lab-a/st-1/later/0", later, 15s);
  ASSERT_TRUE(later_ack.ok()) << later_ack.status().ToString();
  EXPECT_EQ(later_ack->code(), msg::ACK_STORED);
  {
    std::lock_guard<std::mutex> lock(mu);
    EXPECT_EQ(calls["lab-a/st-1/slow/0"], 1);
    EXPECT_EQ(calls["lab-a/st-1/fast/0"], 1);
    EXPECT_EQ(calls["lab-a/st-1/later/0"], 2);  // "not now", then stored
  }
  for (const auto& [id, file] :
       {std::pair{"lab-a_st-1_slow_0", slow}, std::pair{"lab-a_st-1_fast_0", fast},
        std::pair{"lab-a_st-1_later_0", later}}) {
    EXPECT_EQ(ReadAll((root_ / "store" / id).string()), ReadAll(file)) << id;
  }
  const SegmentReceiver::Stats stats = (*receiver)->stats();
  EXPECT_EQ(stats.segments_stored, 3u);
  EXPECT_EQ(stats.segments_deferred, 1u);
  EXPECT_EQ(stats.segments_rejected, 0u);
}

INSTANTIATE_TEST_SUITE_P(InProcess, SegmentPublishFaultTest,
                         ::testing::Values(Combo{Vendor::kInProcess, Vendor::kInProcess, 170}),
                         ComboName);

INSTANTIATE_TEST_SUITE_P(Transports, SegmentTransferTest,
                         ::testing::Values(Combo{Vendor::kInProcess, Vendor::kInProcess, 170},
                                           Combo{Vendor::kFastDds, Vendor::kFastDds, 180},
                                           Combo{Vendor::kCycloneDds, Vendor::kCycloneDds, 190},
                                           Combo{Vendor::kFastDds, Vendor::kCycloneDds, 200},
                                           Combo{Vendor::kCycloneDds, Vendor::kFastDds, 210}),
                         ComboName);

}  // namespace
}  // namespace hilumi::transport
