//! The control layer around the heatflex house: the action space, the 28 observations,
//! controllers (the rule-based benchmark here; ONNX policies in the service), the KPIs and the
//! season runner. Depends on `heatflex-house` and nothing above it.

pub mod action;
pub mod controller;
pub mod env;
pub mod flex;
pub mod guard;
pub mod kpi;
pub mod mpc;
pub mod observation;
pub mod optimum;
pub mod period;
pub mod reward;
pub mod run;
pub mod spec;
pub mod trace;

pub use action::Action;
pub use controller::{
    BandProportional, BatchController, Controller, ControllerError, EachRun, Rbc,
};
pub use env::{BuildingEnv, EnvConfig, EnvError, EpisodeSummary, ScheduleSpec, Step};
pub use flex::{CongestionSchedule, FlexKpis, Forecast};
pub use guard::{DeliveryGuard, GuardRule, GuardSettings, GuardedBatch};
pub use kpi::{KpiAccumulator, KpiSettings, Kpis};
pub use mpc::{ForecastErrorModel, MpcController, MpcSettings};
pub use observation::{OBSERVATION_NAMES, Observation, ObservationBuilder, ObservationSettings};
pub use optimum::{
    Objective, OptimumController, OptimumPlan, OptimumSettings, PlanCache, Transitions,
};
pub use period::{Period, PeriodError};
pub use reward::{Mode, RewardBreakdown, RewardWeights};
pub use run::{
    RunError, RunGroup, RunOptions, RunOutcome, RunState, run, run_groups_until, run_together,
    run_together_until,
};
pub use trace::{TraceRow, write_trace_csv};
