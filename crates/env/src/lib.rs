//! The control layer around the heatflex house: the action space, the 28 observations,
//! controllers (the rule-based benchmark here; ONNX policies in the service), the KPIs and the
//! season runner. Depends on `heatflex-house` and nothing above it.

pub mod action;
pub mod controller;
pub mod kpi;
pub mod observation;
pub mod run;

pub use action::Action;
pub use controller::{Controller, ControllerError, Rbc};
pub use kpi::{KpiAccumulator, KpiSettings, Kpis};
pub use observation::{OBSERVATION_NAMES, Observation, ObservationBuilder, ObservationSettings};
pub use run::{Period, RunError, RunOptions, RunOutcome, TraceRow, run, write_trace_csv};
