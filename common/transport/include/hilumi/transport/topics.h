// Every hilumi topic: its name, the IDL type it carries and its QoS profile.
// docs/topics.md is the human-readable version of this table; keep them in
// step. A third-party DDS application joins a hilumi domain by creating these
// topic names with the type names "hilumi::msg::<Type>" generated from idl/.
#ifndef HILUMI_TRANSPORT_TOPICS_H_
#define HILUMI_TRANSPORT_TOPICS_H_

#include "hilumi/transport/participant.h"
#include "hilumi/transport/qos.h"

namespace hilumi::transport::topics {

// Stations -> anyone (dashboards, viewers). msg::Observation.
inline constexpr TopicDef kObservation{"hilumi/observation", QosProfile::kSensorStream};
// Stations -> anyone: the operator's actions, a_t = state of frame t+1. msg::HumanAction.
inline constexpr TopicDef kAction{"hilumi/action", QosProfile::kSensorStream};

// Stations <-> inference servers.
inline constexpr TopicDef kPolicyRequest{"hilumi/policy_request", QosProfile::kRequestReply};
inline constexpr TopicDef kPolicySamples{"hilumi/policy_samples", QosProfile::kRequestReply};
inline constexpr TopicDef kAdvantageRequest{"hilumi/advantage_request", QosProfile::kRequestReply};
inline constexpr TopicDef kAdvantageScore{"hilumi/advantage_score", QosProfile::kRequestReply};

// Presence announcements. msg::ServerStatus, msg::StationStatus.
inline constexpr TopicDef kServerStatus{"hilumi/server_status", QosProfile::kPresence};
inline constexpr TopicDef kStationStatus{"hilumi/station_status", QosProfile::kPresence};

// Coordinator state. msg::RoundState, msg::ModelVersion.
inline constexpr TopicDef kRoundState{"hilumi/round_state", QosProfile::kState};
inline constexpr TopicDef kModelVersion{"hilumi/model_version", QosProfile::kState};

// Stations <-> coordinator: frame leases.
inline constexpr TopicDef kLeaseRequest{"hilumi/lease_request", QosProfile::kRequestReply};
inline constexpr TopicDef kLeaseGrant{"hilumi/lease_grant", QosProfile::kRequestReply};
inline constexpr TopicDef kLeaseReturn{"hilumi/lease_return", QosProfile::kEvent};

// Stations -> coordinator: sealed segments; coordinator -> stations: acks.
inline constexpr TopicDef kSegmentManifest{"hilumi/segment_manifest", QosProfile::kBulk};
inline constexpr TopicDef kSegmentChunk{"hilumi/segment_chunk", QosProfile::kBulk};
inline constexpr TopicDef kSegmentAck{"hilumi/segment_ack", QosProfile::kEvent};

// Admin CLI <-> coordinator.
inline constexpr TopicDef kAdminCommand{"hilumi/admin_command", QosProfile::kRequestReply};
inline constexpr TopicDef kAdminReply{"hilumi/admin_reply", QosProfile::kRequestReply};

// Stations -> dashboard: operator cues. msg::OperatorEvent.
inline constexpr TopicDef kOperatorEvent{"hilumi/operator_event", QosProfile::kEvent};

}  // namespace hilumi::transport::topics

#endif  // HILUMI_TRANSPORT_TOPICS_H_
