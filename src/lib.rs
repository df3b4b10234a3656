//! heatflex: a service that lets an electricity aggregator sell the flexibility of
//! heat-pump-heated homes, with the trade-offs computed by simulation.
//!
//! Layers (dependencies point down only): `cli` → `simulate` → `heatflex_env` (controllers,
//! observations, KPIs) → `heatflex_house` (physics and data).

pub mod api;
pub mod cli;
pub mod controllers;
pub mod evaluation;
pub mod flex;
pub mod plots;
pub mod report;
pub mod simulate;
pub mod store;
pub mod uftp;
