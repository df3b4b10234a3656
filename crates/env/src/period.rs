//! The simulation period and the study's time steps: what the environment and the season runner
//! both stand on.

use chrono::NaiveDate;
use heatflex_house::calendar;
use serde::Serialize;

/// The plant's communication step (s), as in the study.
pub const COMMUNICATION_STEP_S: f64 = 60.0;
/// The controller's step (s), as in the study.
pub const CONTROL_STEP_S: f64 = 300.0;
/// Communication steps per control step.
pub const STEPS_PER_CONTROL: usize = 5;

/// A simulation period on the calendar: whole days, end exclusive.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Period {
    pub start_s: i64,
    pub end_s: i64,
}

/// A period that cannot be simulated.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PeriodError {
    #[error("end {end} is not after start {start}")]
    EndNotAfterStart { start: NaiveDate, end: NaiveDate },
    #[error(
        "period {start} .. {end} lies outside the data, which cover 2024-01-01 .. 2025-01-01 (end exclusive)"
    )]
    OutsideData { start: NaiveDate, end: NaiveDate },
}

impl Period {
    /// The days `start` up to (not including) `end`, in the simulation calendar (UTC+01:00).
    pub fn from_dates(start: NaiveDate, end: NaiveDate) -> Result<Self, PeriodError> {
        if end <= start {
            return Err(PeriodError::EndNotAfterStart { start, end });
        }
        let (start_s, end_s) = (
            calendar::seconds_of_date(start),
            calendar::seconds_of_date(end),
        );
        if start_s < 0 || end_s > calendar::SECONDS {
            return Err(PeriodError::OutsideData { start, end });
        }
        Ok(Self { start_s, end_s })
    }

    /// A period of whole control steps between two simulation times, inside the data.
    pub fn new(start_s: i64, end_s: i64) -> Result<Self, String> {
        let step = CONTROL_STEP_S as i64;
        if start_s % step != 0 || end_s % step != 0 {
            return Err(format!(
                "period {start_s}..{end_s} s is not aligned to {step} s control steps"
            ));
        }
        if end_s <= start_s {
            return Err(format!(
                "period end {end_s} s is not after its start {start_s} s"
            ));
        }
        if start_s < 0 || end_s > calendar::SECONDS {
            return Err(format!(
                "period {start_s}..{end_s} s lies outside the data (0..{} s)",
                calendar::SECONDS
            ));
        }
        Ok(Self { start_s, end_s })
    }

    /// Number of control steps in the period.
    pub fn control_steps(&self) -> usize {
        ((self.end_s - self.start_s) as f64 / CONTROL_STEP_S) as usize
    }
}
