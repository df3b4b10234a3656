//! Native UFTP (Shapeshifter 3.1.0): heatflex as an aggregator (AGR) participant. DSOs POST
//! signed messages to `/shapeshifter/api/v3/message`; heatflex verifies them against its
//! participant registry, answers HTTP 200 at once and replies later with its own signed POSTs,
//! which an outbox delivers in order per peer with retries. FlexRequests and FlexOrders go
//! through the same code path as the JSON API, so their offers and orders are the same records.

pub mod agent;
pub mod endpoint;
pub mod keys;
pub mod messages;
pub mod xml;
