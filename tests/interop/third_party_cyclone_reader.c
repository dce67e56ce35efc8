/* A third-party DDS application built only from idl/: plain C against the
 * Cyclone DDS 0.10 API and the types idlc generates from idl/hilumi/*.idl.
 * It does not link any hilumi code. It reads one PolicyRequest that a hilumi
 * process publishes, checks its fields against the documented fixture, and
 * answers with an OperatorEvent "thirdparty-ack" that hilumi must decode.
 * Exit 0 = read and verified. Usage: third_party_cyclone_reader DOMAIN */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "dds/dds.h"
#include "hilumi/inference.h"
#include "hilumi/status.h"

static int check_image(const hilumi_msg_Image* img, unsigned mul, const char* name) {
  if (img->data._length != 60000) {
    fprintf(stderr, "%s: %u bytes, expected 60000\n", name, img->data._length);
    return 0;
  }
  for (unsigned i = 0; i < img->data._length; i++) {
    if (img->data._buffer[i] != (unsigned char)((i * mul) % 256)) {
      fprintf(stderr, "%s: byte %u differs\n", name, i);
      return 0;
    }
  }
  return 1;
}

int main(int argc, char** argv) {
  const dds_domainid_t domain = argc > 1 ? (dds_domainid_t)atoi(argv[1]) : 160;
  const char* config =
      "<CycloneDDS><Domain id=\"any\"><General><Interfaces><NetworkInterface "
      "address=\"127.0.0.1\"/>"
      "</Interfaces><AllowMulticast>false</AllowMulticast></General><Discovery>"
      "<ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>31</"
      "MaxAutoParticipantIndex>"
      "<Peers><Peer address=\"127.0.0.1\"/></Peers></Discovery></Domain></CycloneDDS>";
  dds_entity_t dom = dds_create_domain(domain, config);
  if (dom < 0) {
    fprintf(stderr, "domain: %s\n", dds_strretcode(dom));
    return 2;
  }
  dds_entity_t pp = dds_create_participant(domain, NULL, NULL);
  dds_entity_t req_topic =
      dds_create_topic(pp, &hilumi_msg_PolicyRequest_desc, "hilumi/policy_request", NULL, NULL);
  dds_entity_t ev_topic =
      dds_create_topic(pp, &hilumi_msg_OperatorEvent_desc, "hilumi/operator_event", NULL, NULL);
  if (pp < 0 || req_topic < 0 || ev_topic < 0) {
    fprintf(stderr, "entities failed\n");
    return 2;
  }

  /* QoS as docs/topics.md says: request_reply = reliable, volatile, keep last 16. */
  dds_qos_t* qos = dds_create_qos();
  dds_qset_reliability(qos, DDS_RELIABILITY_RELIABLE, DDS_SECS(1));
  dds_qset_history(qos, DDS_HISTORY_KEEP_LAST, 16);
  dds_entity_t reader = dds_create_reader(pp, req_topic, qos, NULL);
  dds_qset_history(qos, DDS_HISTORY_KEEP_LAST, 64);
  dds_entity_t writer = dds_create_writer(pp, ev_topic, qos, NULL);
  dds_delete_qos(qos);

  void* samples[1] = {NULL};
  dds_sample_info_t info;
  int ok = 0;
  for (int tries = 0; tries < 300 && !ok; tries++) {
    dds_return_t n = dds_take(reader, samples, &info, 1, 1);
    if (n == 1 && info.valid_data) {
      const hilumi_msg_PolicyRequest* r = samples[0];
      ok = strcmp(r->header.client_id, "fixture") == 0 && r->num_samples == 10 &&
           r->chunk_length == 20 && strcmp(r->prompt, "stack the cube Advantage: positive") == 0 &&
           r->observation.id.frame == 42 && r->observation.state.position.x == 0.1 &&
           r->observation.state.position.y == 0.2 && r->observation.state.position.z == 0.3 &&
           r->observation.state.orientation.w == 1.0 && r->observation.state.gripper == 0.04 &&
           check_image(&r->observation.wrist, 7, "wrist") &&
           check_image(&r->observation.third, 13, "third");
      printf("third-party reader: PolicyRequest client=%s N=%u T=%u frame=%llu wrist=%u B -> %s\n",
             r->header.client_id, r->num_samples, r->chunk_length,
             (unsigned long long)r->observation.id.frame, r->observation.wrist.data._length,
             ok ? "fields as documented" : "MISMATCH");
      dds_return_loan(reader, samples, n);
      samples[0] = NULL;
      if (!ok) return 1;
    } else {
      if (n > 0) {
        dds_return_loan(reader, samples, n);
        samples[0] = NULL;
      }
      dds_sleepfor(DDS_MSECS(100));
    }
  }
  if (!ok) {
    fprintf(stderr, "no PolicyRequest within 30 s\n");
    return 1;
  }

  hilumi_msg_OperatorEvent ack;
  memset(&ack, 0, sizeof ack);
  ack.id.site = "third-party";
  ack.id.station = "c-reader";
  ack.id.episode = "";
  ack.message = "thirdparty-ack";
  ack.kind = hilumi_msg_EVENT_WARNING;
  for (int i = 0; i < 20; i++) {
    dds_write(writer, &ack);
    dds_sleepfor(DDS_MSECS(100));
  }
  dds_delete(dom);
  return 0;
}
