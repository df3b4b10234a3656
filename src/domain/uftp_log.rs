//! UFTP as heatflex records it: the participants it trades with and every message received or
//! sent, with its delivery and answer (the log is also the outbox).

/// A participant heatflex trades with.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Participant {
    pub domain: String,
    /// `AGR`, `CRO` or `DSO`.
    pub role: String,
    /// Base64 Ed25519 public key (32 bytes).
    pub public_key: String,
    /// URL their messages are POSTed to.
    pub endpoint: String,
    /// For a DSO: the congestion points it may send FlexRequests for.
    pub congestion_points: Vec<String>,
    /// For a DSO: its market's time zone and ISP length (its day-ahead D-Prognoses').
    pub time_zone: String,
    pub isp_duration: String,
    pub created_at: String,
    pub updated_at: String,
}

/// A UFTP message received or sent, with its delivery and answer.
#[derive(Debug, Clone)]
pub struct UftpMessage {
    pub seq: i64,
    /// `in` or `out`.
    pub direction: String,
    pub peer_domain: String,
    pub peer_role: String,
    pub message_type: String,
    pub message_id: String,
    pub conversation_id: String,
    /// The message this one answers or refers to.
    pub reference_message_id: Option<String>,
    /// heatflex's record: the D-prognosis, offer or order id.
    pub record_id: Option<String>,
    pub congestion_point: Option<String>,
    pub period: Option<String>,
    pub isp_duration: Option<String>,
    /// The inner payload exactly as signed.
    pub xml: String,
    /// in: `received`, `processed`; out: `pending`, `delivered`, `failed`.
    pub status: String,
    /// in: heatflex's answer; out: the peer's answer.
    pub result: Option<String>,
    pub rejection_reason: Option<String>,
    pub attempts: i64,
    pub next_attempt_at: Option<String>,
    pub last_error: Option<String>,
    pub created_at: String,
    pub delivered_at: Option<String>,
}

/// A message to log.
#[derive(Debug, Clone, Default)]
pub struct NewUftpMessage {
    pub peer_domain: String,
    pub peer_role: String,
    pub message_type: String,
    pub message_id: String,
    pub conversation_id: String,
    pub reference_message_id: Option<String>,
    pub record_id: Option<String>,
    pub congestion_point: Option<String>,
    pub period: Option<String>,
    pub isp_duration: Option<String>,
    pub xml: String,
}
