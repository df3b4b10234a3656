//! heatflex: a service that lets an electricity aggregator sell the flexibility of
//! heat-pump-heated homes, with the trade-offs computed by simulation.
//!
//! Layers, dependencies pointing down only:
//!
//! ```text
//! faces      api (JSON, OpenAPI)   uftp (signed XML)   cli      <- startup, workers, config
//!                  \                   /                 |
//!            http (problem documents, extractors, limits) |
//!                          \       /                      |
//! service    service: the use cases (Services), ServiceError
//!                  |              |              |
//! below      domain (types,   flex (twin,    store (traits,     simulate, evaluation,
//!            records, jobs)   offers)        SQLite)            report, plots, controllers
//!            (telemetry: the metrics every layer records, named in one place)
//!                                  \                                 /
//! crates                 heatflex_env (controllers, observations, KPIs) -> heatflex_house
//! ```
//!
//! `api` and `uftp` never import each other: `startup` merges their routers and gives each its
//! part of the application state. Records are read and written under their owner; evaluation
//! jobs and the UFTP outbox are claimed from the store under leases (`workers`).

pub mod access_cli;
pub mod api;
pub mod calibration;
pub mod calibration_cli;
pub mod cli;
pub mod config;
pub mod controllers;
pub mod domain;
pub mod emulate_cli;
pub mod evaluation;
pub mod flex;
pub mod guard_evaluation;
pub mod house_file;
pub mod http;
pub mod plots;
pub mod portfolio;
pub mod report;
pub mod service;
pub mod simulate;
pub mod startup;
pub mod store;
pub mod telemetry;
pub mod uftp;
pub mod workers;
