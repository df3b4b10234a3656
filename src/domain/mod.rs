//! The domain: identifiers, quantities and ISP days that check themselves when they are made, the
//! UFTP rejection reasons, participants and their keys, owners, and the records and work items
//! heatflex keeps. Nothing
//! here knows HTTP, OpenAPI, SQL or XML.

pub mod access;
pub mod accuracy;
pub mod address;
pub mod clock;
pub mod day_ahead;
pub mod dispatch;
pub mod history;
pub mod jobs;
pub mod keys;
pub mod measurement;
pub mod metering;
pub mod owner;
pub mod participant;
pub mod records;
pub mod rejection;
pub mod settlement;
pub mod signals;
pub mod time;
pub mod uftp_log;
pub mod units;
pub mod weather;

pub use address::{EntityAddress, ParseError, UftpId, is_uuid};
pub use clock::Clock;
pub use owner::Owner;
pub use participant::{Role, check_participant, is_domain};
pub use rejection::RejectionReason;
pub use time::{IspDay, IspDuration};
pub use units::{Celsius, KilowattHours, Watts};
