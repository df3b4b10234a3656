//! UFTP 3.1.0 messages as heatflex (an AGR) receives and sends them: the SignedMessage envelope,
//! the metadata every payload carries, the inner messages it acts on, and builders for the
//! messages it emits. Attribute names and types follow the 3.1.0 XSDs (`uftp/xsd/`).

use chrono::{DateTime, FixedOffset, NaiveDate, SecondsFormat, Utc};

use super::xml::{self, Element, Node, XmlError};

pub const VERSION: &str = "3.1.0";

pub use crate::domain::Role;

/// `<SignedMessage SenderDomain SenderRole Body/>`.
#[derive(Debug, Clone, PartialEq)]
pub struct Envelope {
    pub sender_domain: String,
    pub sender_role: Role,
    pub body: String,
}

pub fn parse_envelope(text: &str) -> Result<Envelope, XmlError> {
    let doc = xml::parse(text)?;
    let root = Node::root(&doc, "SignedMessage");
    if root.name() != "SignedMessage" || root.node.tag_name().namespace().is_some() {
        return Err(XmlError::new(
            "document",
            format!("the root element is `{}`, not SignedMessage", root.name()),
        ));
    }
    let role = root.req("SenderRole")?;
    Ok(Envelope {
        sender_domain: root.domain("SenderDomain")?.to_owned(),
        sender_role: Role::parse(role).ok_or_else(|| {
            XmlError::new(
                "SignedMessage@SenderRole",
                format!("`{role}` is not AGR, CRO or DSO"),
            )
        })?,
        body: root.req("Body")?.to_owned(),
    })
}

pub fn envelope_xml(sender_domain: &str, role: Role, body: &str) -> String {
    Element::new("SignedMessage")
        .attr("SenderDomain", sender_domain)
        .attr("SenderRole", role.as_str())
        .attr("Body", body)
        .to_document()
}

/// Every UFTP message type, with what an AGR does with it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MessageType {
    pub name: &'static str,
    /// Whether an AGR accepts it (from a DSO, or any role for TestMessage).
    pub agr_accepts: bool,
    /// Its response type and the response's reference attribute, if it is a request.
    pub response: Option<(&'static str, &'static str)>,
    /// For a response: the attribute naming the message it answers.
    pub answers: Option<&'static str>,
}

const fn t(
    name: &'static str,
    agr_accepts: bool,
    response: Option<(&'static str, &'static str)>,
    answers: Option<&'static str>,
) -> MessageType {
    MessageType {
        name,
        agr_accepts,
        response,
        answers,
    }
}

pub const MESSAGE_TYPES: &[MessageType] = &[
    t(
        "FlexRequest",
        true,
        Some(("FlexRequestResponse", "FlexRequestMessageID")),
        None,
    ),
    t(
        "FlexOrder",
        true,
        Some(("FlexOrderResponse", "FlexOrderMessageID")),
        None,
    ),
    t(
        "FlexReservationUpdate",
        true,
        Some((
            "FlexReservationUpdateResponse",
            "FlexReservationUpdateMessageID",
        )),
        None,
    ),
    t(
        "FlexSettlement",
        true,
        Some(("FlexSettlementResponse", "FlexSettlementMessageID")),
        None,
    ),
    t("TestMessage", true, Some(("TestMessageResponse", "")), None),
    t("TestMessageResponse", true, None, None),
    t(
        "D-PrognosisResponse",
        true,
        None,
        Some("D-PrognosisMessageID"),
    ),
    t("FlexOfferResponse", true, None, Some("FlexOfferMessageID")),
    t(
        "FlexOfferRevocationResponse",
        true,
        None,
        Some("FlexOfferRevocationMessageID"),
    ),
    t("MeteringResponse", true, None, Some("MeteringMessageID")),
    t(
        "AGRPortfolioQueryResponse",
        true,
        None,
        Some("AGRPortfolioQueryMessageID"),
    ),
    t(
        "AGRPortfolioUpdateResponse",
        true,
        None,
        Some("AGRPortfolioUpdateMessageID"),
    ),
    // Messages an AGR sends, or that travel between other roles.
    t(
        "D-Prognosis",
        false,
        Some(("D-PrognosisResponse", "D-PrognosisMessageID")),
        None,
    ),
    t(
        "FlexOffer",
        false,
        Some(("FlexOfferResponse", "FlexOfferMessageID")),
        None,
    ),
    t(
        "FlexOfferRevocation",
        false,
        Some((
            "FlexOfferRevocationResponse",
            "FlexOfferRevocationMessageID",
        )),
        None,
    ),
    t(
        "Metering",
        false,
        Some(("MeteringResponse", "MeteringMessageID")),
        None,
    ),
    t("FlexRequestResponse", false, None, None),
    t("FlexOrderResponse", false, None, None),
    t("FlexReservationUpdateResponse", false, None, None),
    t("FlexSettlementResponse", false, None, None),
    t("AGRPortfolioUpdate", false, None, None),
    t("AGRPortfolioQuery", false, None, None),
    t("DSOPortfolioUpdate", false, None, None),
    t("DSOPortfolioUpdateResponse", false, None, None),
    t("DSOPortfolioQuery", false, None, None),
    t("DSOPortfolioQueryResponse", false, None, None),
];

pub fn message_type(name: &str) -> Option<&'static MessageType> {
    MESSAGE_TYPES.iter().find(|m| m.name == name)
}

/// The attributes of every payload message.
#[derive(Debug, Clone, PartialEq)]
pub struct Meta {
    pub version: String,
    pub sender_domain: String,
    pub recipient_domain: String,
    pub time_stamp: DateTime<FixedOffset>,
    pub message_id: String,
    pub conversation_id: String,
}

/// The attributes of a FlexMessage (D-Prognosis, FlexRequest, FlexOffer, FlexOrder).
#[derive(Debug, Clone, PartialEq)]
pub struct FlexHeader {
    pub isp_duration: String,
    pub time_zone: String,
    pub period: NaiveDate,
    pub congestion_point: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Disposition {
    Available,
    Requested,
}

#[derive(Debug, Clone, PartialEq)]
pub struct FlexRequestIsp {
    pub disposition: Disposition,
    pub min_power: i64,
    pub max_power: i64,
    pub start: i64,
    pub duration: i64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct FlexRequest {
    pub header: FlexHeader,
    pub revision: i64,
    pub expiration: DateTime<FixedOffset>,
    pub isps: Vec<FlexRequestIsp>,
}

/// `Power` for `Duration` ISPs from `Start`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PowerIsp {
    pub power: i64,
    pub start: i64,
    pub duration: i64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct FlexOrder {
    pub header: FlexHeader,
    pub flex_offer_message_id: Option<String>,
    pub price: f64,
    pub currency: String,
    pub order_reference: String,
    pub option_reference: Option<String>,
    pub activation_factor: f64,
    pub isps: Vec<PowerIsp>,
}

/// One ISP of a DSO's FlexOrderSettlement (W).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SettlementIsp {
    pub start: i64,
    pub duration: i64,
    pub baseline_power: i64,
    pub ordered_flex_power: i64,
    pub actual_power: i64,
    pub delivered_flex_power: i64,
    pub power_deficiency: i64,
}

/// One order of a DSO's FlexSettlement.
#[derive(Debug, Clone, PartialEq)]
pub struct FlexOrderSettlement {
    pub order_reference: Option<String>,
    pub period: NaiveDate,
    pub congestion_point: String,
    pub d_prognosis_message_id: Option<String>,
    pub price: f64,
    pub penalty: f64,
    pub net_settlement: f64,
    pub isps: Vec<SettlementIsp>,
}

/// A DSO's FlexSettlement: its orders of the period (ContractSettlement elements, for bilateral
/// contracts heatflex does not hold, are not read).
#[derive(Debug, Clone, PartialEq)]
pub struct FlexSettlement {
    pub period_start: NaiveDate,
    pub period_end: NaiveDate,
    pub currency: String,
    pub orders: Vec<FlexOrderSettlement>,
}

/// The `Result` and reference of a response.
#[derive(Debug, Clone, PartialEq)]
pub struct Answer {
    pub reference: Option<String>,
    pub result: Option<String>,
    pub rejection_reason: Option<String>,
}

#[derive(Debug, Clone, PartialEq)]
pub enum Body {
    FlexRequest(FlexRequest),
    FlexOrder(FlexOrder),
    FlexSettlement(FlexSettlement),
    Answer(Answer),
    /// A type heatflex checks only for its metadata.
    Other,
}

/// A parsed inner message.
#[derive(Debug, Clone, PartialEq)]
pub struct Message {
    pub kind: &'static MessageType,
    pub meta: Meta,
    pub body: Body,
}

fn header(root: &Node) -> Result<FlexHeader, XmlError> {
    let isp_duration = root.req("ISP-Duration")?;
    if !isp_duration.starts_with('P') {
        return Err(XmlError::new(
            format!("{}@ISP-Duration", root.path()),
            format!("`{isp_duration}` is not an xs:duration"),
        ));
    }
    let time_zone = root.req("TimeZone")?;
    if !xml::is_time_zone(time_zone) {
        return Err(XmlError::new(
            format!("{}@TimeZone", root.path()),
            format!("`{time_zone}` is not a time zone name such as Europe/Stockholm"),
        ));
    }
    let congestion_point = root.req("CongestionPoint")?;
    if congestion_point
        .parse::<crate::domain::EntityAddress>()
        .is_err()
    {
        return Err(XmlError::new(
            format!("{}@CongestionPoint", root.path()),
            format!("`{congestion_point}` is not an EntityAddress"),
        ));
    }
    Ok(FlexHeader {
        isp_duration: isp_duration.to_owned(),
        time_zone: time_zone.to_owned(),
        period: root.date("Period")?,
        congestion_point: congestion_point.to_owned(),
    })
}

fn positive(node: &Node, attr: &str, value: i64) -> Result<i64, XmlError> {
    if value >= 1 {
        Ok(value)
    } else {
        Err(XmlError::new(
            format!("{}@{attr}", node.path()),
            format!("`{value}` is not a positive integer"),
        ))
    }
}

fn power_isps(root: &Node) -> Result<Vec<PowerIsp>, XmlError> {
    let children = root.children("ISP");
    if children.is_empty() {
        return Err(XmlError::new(
            root.path(),
            "at least one ISP element is required",
        ));
    }
    children
        .iter()
        .map(|(path, n)| {
            let n = Node::new(*n, path);
            Ok(PowerIsp {
                power: n.integer("Power")?,
                start: positive(&n, "Start", n.integer("Start")?)?,
                duration: positive(&n, "Duration", n.opt_integer("Duration", 1)?)?,
            })
        })
        .collect()
}

// Long because UFTP has many message types, each a few lines of this one pass over the schema's
// structure.
/// Parses and checks an inner payload against the schema's structure (required attributes and
/// their types). It does not judge the content: that is the processing's job.
pub fn parse_message(text: &str) -> Result<Message, XmlError> {
    let doc = xml::parse(text)?;
    let name = doc.root_element().tag_name().name();
    if doc.root_element().tag_name().namespace().is_some() {
        return Err(XmlError::new(
            "document",
            "UFTP messages have no XML namespace",
        ));
    }
    let kind = message_type(name).ok_or_else(|| {
        XmlError::new("document", format!("`{name}` is not a UFTP 3.1.0 message"))
    })?;
    let root = Node::root(&doc, kind.name);
    let version = root.req("Version")?;
    let version_ok = version.split('.').count() == 3
        && version
            .split('.')
            .all(|p| !p.is_empty() && p.bytes().all(|b| b.is_ascii_digit()));
    if !version_ok {
        return Err(XmlError::new(
            format!("{name}@Version"),
            format!("`{version}` is not a version such as 3.1.0"),
        ));
    }
    let meta = Meta {
        version: version.to_owned(),
        sender_domain: root.domain("SenderDomain")?.to_owned(),
        recipient_domain: root.domain("RecipientDomain")?.to_owned(),
        time_stamp: root.date_time("TimeStamp")?,
        message_id: root.uuid("MessageID")?.to_owned(),
        conversation_id: root.uuid("ConversationID")?.to_owned(),
    };
    let body = match kind.name {
        "FlexRequest" => {
            let children = root.children("ISP");
            if children.is_empty() {
                return Err(XmlError::new(name, "at least one ISP element is required"));
            }
            let isps = children
                .iter()
                .map(|(path, n)| {
                    let n = Node::new(*n, path);
                    let disposition = match n.opt("Disposition") {
                        None | Some("Available") => Disposition::Available,
                        Some("Requested") => Disposition::Requested,
                        Some(other) => {
                            return Err(XmlError::new(
                                format!("{path}@Disposition"),
                                format!("`{other}` is not Available or Requested"),
                            ));
                        }
                    };
                    Ok(FlexRequestIsp {
                        disposition,
                        min_power: n.integer("MinPower")?,
                        max_power: n.integer("MaxPower")?,
                        start: positive(&n, "Start", n.integer("Start")?)?,
                        duration: positive(&n, "Duration", n.opt_integer("Duration", 1)?)?,
                    })
                })
                .collect::<Result<_, _>>()?;
            Body::FlexRequest(FlexRequest {
                header: header(&root)?,
                revision: root.integer("Revision")?,
                expiration: root.date_time("ExpirationDateTime")?,
                isps,
            })
        }
        "FlexOrder" => Body::FlexOrder(FlexOrder {
            header: header(&root)?,
            flex_offer_message_id: root.opt_uuid("FlexOfferMessageID")?.map(str::to_owned),
            price: root.decimal("Price")?,
            currency: root.req("Currency")?.to_owned(),
            order_reference: root.req("OrderReference")?.to_owned(),
            option_reference: root.opt("OptionReference").map(str::to_owned),
            activation_factor: match root.opt("ActivationFactor") {
                None => 1.0,
                Some(_) => root.decimal("ActivationFactor")?,
            },
            isps: power_isps(&root)?,
        }),
        // UFTP 3.0/3.1's XSD gives FlexSettlement a `Result` (it extends the response type) and
        // needs a ContractSettlement: neither is required or read here.
        "FlexSettlement" => Body::FlexSettlement(flex_settlement(&root)?),
        _ => match kind.answers {
            Some(attr) => {
                let result = root.req("Result")?;
                if result != "Accepted" && result != "Rejected" {
                    return Err(XmlError::new(
                        format!("{name}@Result"),
                        format!("`{result}` is not Accepted or Rejected"),
                    ));
                }
                Body::Answer(Answer {
                    reference: Some(root.uuid(attr)?.to_owned()),
                    result: Some(result.to_owned()),
                    rejection_reason: root.opt("RejectionReason").map(str::to_owned),
                })
            }
            None => Body::Other,
        },
    };
    Ok(Message { kind, meta, body })
}

fn optional_decimal(node: &Node, attr: &str) -> Result<f64, XmlError> {
    match node.opt(attr) {
        None => Ok(0.0),
        Some(_) => node.decimal(attr),
    }
}

fn flex_settlement(root: &Node) -> Result<FlexSettlement, XmlError> {
    let orders = root
        .children("FlexOrderSettlement")
        .iter()
        .map(|(path, n)| {
            let n = Node::new(*n, path);
            let isps = n
                .children("ISP")
                .iter()
                .map(|(path, i)| {
                    let i = Node::new(*i, path);
                    Ok(SettlementIsp {
                        start: positive(&i, "Start", i.integer("Start")?)?,
                        duration: positive(&i, "Duration", i.opt_integer("Duration", 1)?)?,
                        baseline_power: i.integer("BaselinePower")?,
                        ordered_flex_power: i.integer("OrderedFlexPower")?,
                        actual_power: i.integer("ActualPower")?,
                        delivered_flex_power: i.integer("DeliveredFlexPower")?,
                        power_deficiency: i.opt_integer("PowerDeficiency", 0)?,
                    })
                })
                .collect::<Result<Vec<_>, XmlError>>()?;
            if isps.is_empty() {
                return Err(XmlError::new(
                    n.path(),
                    "at least one ISP element is required",
                ));
            }
            let congestion_point = n.req("CongestionPoint")?;
            if congestion_point
                .parse::<crate::domain::EntityAddress>()
                .is_err()
            {
                return Err(XmlError::new(
                    format!("{}@CongestionPoint", n.path()),
                    format!("`{congestion_point}` is not an EntityAddress"),
                ));
            }
            Ok(FlexOrderSettlement {
                order_reference: n.opt("OrderReference").map(str::to_owned),
                period: n.date("Period")?,
                congestion_point: congestion_point.to_owned(),
                d_prognosis_message_id: n.opt_uuid("D-PrognosisMessageID")?.map(str::to_owned),
                price: n.decimal("Price")?,
                penalty: optional_decimal(&n, "Penalty")?,
                net_settlement: n.decimal("NetSettlement")?,
                isps,
            })
        })
        .collect::<Result<Vec<_>, XmlError>>()?;
    Ok(FlexSettlement {
        period_start: root.date("PeriodStart")?,
        period_end: root.date("PeriodEnd")?,
        currency: root.req("Currency")?.to_owned(),
        orders,
    })
}

/// How heatflex finds one order of a DSO's settlement: Accepted, or Disputed with the reason.
#[derive(Debug, Clone, PartialEq)]
pub struct OrderSettlementStatus {
    pub order_reference: Option<String>,
    pub dispute_reason: Option<String>,
}

/// FlexSettlementResponse: Accepted or Rejected (a reason), and a status per order (the XSD
/// wants at least one).
pub fn flex_settlement_response(
    meta: &Meta,
    reference: &str,
    rejection: Option<&str>,
    statuses: &[OrderSettlementStatus],
) -> Element {
    let mut e = response(
        "FlexSettlementResponse",
        "FlexSettlementMessageID",
        meta,
        reference,
        rejection,
    );
    for status in statuses {
        e = e.child(
            Element::new("FlexOrderSettlementStatus")
                .opt_attr("OrderReference", status.order_reference.as_deref())
                .attr(
                    "Disposition",
                    if status.dispute_reason.is_some() {
                        "Disputed"
                    } else {
                        "Accepted"
                    },
                )
                .opt_attr("DisputeReason", status.dispute_reason.as_deref()),
        );
    }
    e
}

/// A new message's metadata: our domain, now, a fresh MessageID.
pub fn new_meta(sender: &str, recipient: &str, conversation_id: Option<&str>) -> Meta {
    Meta {
        version: VERSION.into(),
        sender_domain: sender.into(),
        recipient_domain: recipient.into(),
        time_stamp: Utc::now().fixed_offset(),
        message_id: uuid::Uuid::new_v4().to_string(),
        conversation_id: conversation_id
            .map(str::to_owned)
            .unwrap_or_else(|| uuid::Uuid::new_v4().to_string()),
    }
}

/// The MessageID of the message `sender` sends as `kind` because of message `cause` from `peer`:
/// a name-based UUID (version 5), so that processing the same received message again (after a
/// crash) makes the same MessageID, which the log queues once.
pub fn derived_message_id(sender: &str, peer: &str, cause: &str, kind: &str) -> String {
    let namespace = uuid::Uuid::new_v5(&uuid::Uuid::NAMESPACE_DNS, sender.as_bytes());
    uuid::Uuid::new_v5(&namespace, format!("{peer}\n{cause}\n{kind}").as_bytes()).to_string()
}

fn with_meta(name: &'static str, meta: &Meta) -> Element {
    Element::new(name)
        .attr("Version", &meta.version)
        .attr("SenderDomain", &meta.sender_domain)
        .attr("RecipientDomain", &meta.recipient_domain)
        .attr(
            "TimeStamp",
            meta.time_stamp.to_rfc3339_opts(SecondsFormat::Millis, true),
        )
        .attr("MessageID", &meta.message_id)
        .attr("ConversationID", &meta.conversation_id)
}

fn with_header(e: Element, h: &FlexHeader) -> Element {
    e.attr("ISP-Duration", &h.isp_duration)
        .attr("TimeZone", &h.time_zone)
        .attr("Period", h.period)
        .attr("CongestionPoint", &h.congestion_point)
}

/// A response: `Result`, the reason when rejected, and the reference attribute.
pub fn response(
    name: &'static str,
    reference_attr: &'static str,
    meta: &Meta,
    reference: &str,
    rejection: Option<&str>,
) -> Element {
    let result = if rejection.is_some() {
        "Rejected"
    } else {
        "Accepted"
    };
    with_meta(name, meta)
        .attr("Result", result)
        .opt_attr("RejectionReason", rejection)
        .attr(reference_attr, reference)
}

/// TestMessageResponse: in 3.1.0 a plain payload message (no `Result`).
pub fn test_message_response(meta: &Meta) -> Element {
    with_meta("TestMessageResponse", meta)
}

pub fn d_prognosis(meta: &Meta, header: &FlexHeader, revision: i64, isps: &[PowerIsp]) -> Element {
    let mut e = with_header(with_meta("D-Prognosis", meta), header).attr("Revision", revision);
    for isp in isps {
        e = e.child(power_isp(isp));
    }
    e
}

/// A Metering message: a connection's day, its `Power` (kW) and `ImportEnergy` (kWh) profiles.
pub fn metering(
    meta: &Meta,
    ean: &str,
    period: chrono::NaiveDate,
    (time_zone, isp_duration): (&str, &str),
    revision: i64,
    values: &crate::domain::metering::MeteredDay,
) -> Element {
    let profile = |kind: &str, unit: &str, values: &[String]| {
        values.iter().enumerate().fold(
            Element::new("Profile")
                .attr("ProfileType", kind)
                .attr("Unit", unit),
            |e, (n, v)| e.child(Element::new("ISP").attr("Start", n + 1).attr("Value", v)),
        )
    };
    with_meta("Metering", meta)
        .attr("Revision", revision)
        .attr("ISP-Duration", isp_duration)
        .attr("TimeZone", time_zone)
        .attr("Period", period)
        .attr("EAN", ean)
        .child(profile("Power", "kW", &values.power_kw))
        .child(profile("ImportEnergy", "kWh", &values.import_kwh))
}

fn power_isp(isp: &PowerIsp) -> Element {
    Element::new("ISP")
        .attr("Power", isp.power)
        .attr("Start", isp.start)
        .attr("Duration", isp.duration)
}

/// One option of a FlexOffer.
#[derive(Debug, Clone, PartialEq)]
pub struct OfferOption {
    pub option_reference: String,
    pub price: f64,
    pub min_activation_factor: f64,
    pub isps: Vec<PowerIsp>,
}

/// Four fraction digits, as CurrencyAmountType allows (and never `-0.0000`).
pub fn price_text(price: f64) -> String {
    let text = format!("{:.4}", price);
    if text
        .trim_start_matches('-')
        .bytes()
        .all(|b| b == b'0' || b == b'.')
    {
        "0.0000".into()
    } else {
        text
    }
}

/// Two fraction digits in 0.01..1.00, as ActivationFactorType allows.
pub fn factor_text(factor: f64) -> String {
    format!("{:.2}", factor.clamp(0.01, 1.0))
}

#[allow(clippy::too_many_arguments)]
pub fn flex_offer(
    meta: &Meta,
    header: &FlexHeader,
    expiration: DateTime<FixedOffset>,
    flex_request_message_id: &str,
    d_prognosis_message_id: Option<&str>,
    currency: &str,
    options: &[OfferOption],
) -> Element {
    let mut e = with_header(with_meta("FlexOffer", meta), header)
        .attr(
            "ExpirationDateTime",
            expiration.to_rfc3339_opts(SecondsFormat::Millis, true),
        )
        .attr("FlexRequestMessageID", flex_request_message_id)
        .opt_attr("D-PrognosisMessageID", d_prognosis_message_id)
        .attr("Currency", currency);
    for o in options {
        let mut option = Element::new("OfferOption")
            .attr("OptionReference", &o.option_reference)
            .attr("Price", price_text(o.price))
            .attr("MinActivationFactor", factor_text(o.min_activation_factor));
        for isp in &o.isps {
            option = option.child(power_isp(isp));
        }
        e = e.child(option);
    }
    e
}

/// Merges consecutive ISPs of equal power into one element (`Duration` > 1).
pub fn runs(powers: &[(i64, i64)]) -> Vec<PowerIsp> {
    let mut out: Vec<PowerIsp> = Vec::new();
    for &(start, power) in powers {
        match out.last_mut() {
            Some(last) if last.power == power && last.start + last.duration == start => {
                last.duration += 1;
            }
            _ => out.push(PowerIsp {
                power,
                start,
                duration: 1,
            }),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_derived_message_id_is_a_uuid_fixed_by_sender_peer_cause_and_kind() {
        let id = derived_message_id("agr.example", "dso.example", "m-1", "FlexOffer");
        assert_eq!(
            id,
            derived_message_id("agr.example", "dso.example", "m-1", "FlexOffer")
        );
        assert_eq!(uuid::Uuid::parse_str(&id).unwrap().get_version_num(), 5);
        for other in [
            derived_message_id("agr2.example", "dso.example", "m-1", "FlexOffer"),
            derived_message_id("agr.example", "dso2.example", "m-1", "FlexOffer"),
            derived_message_id("agr.example", "dso.example", "m-2", "FlexOffer"),
            derived_message_id("agr.example", "dso.example", "m-1", "FlexRequestResponse"),
        ] {
            assert_ne!(id, other);
        }
    }
}
