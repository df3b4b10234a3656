//! A measurement of a real house: indoor and tank temperature (and optionally electric power) at
//! an instant, checked when it is made. The twin of a day starts from the latest one before the
//! day (see `crate::flex::twin`).

use chrono::{DateTime, Utc};

/// Plausible ranges; outside them a value is a sensor or unit error.
pub const INDOOR_RANGE_C: (f64, f64) = (0.0, 40.0);
pub const TANK_RANGE_C: (f64, f64) = (5.0, 95.0);
pub const POWER_RANGE_W: (f64, f64) = (0.0, 30_000.0);
/// How far in the future a time stamp may lie (clock skew between the house and heatflex).
pub const MAX_CLOCK_SKEW_S: i64 = 300;

/// A field of a measurement that is not acceptable.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{detail}")]
pub struct MeasurementError {
    pub field: &'static str,
    pub detail: String,
}

/// What a house reports: the temperatures (and optionally the power) at an instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    pub measured_at: DateTime<Utc>,
    pub indoor_c: f64,
    pub tank_c: f64,
    pub power_w: Option<f64>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Measurement {
    pub id: String,
    pub building_id: String,
    pub measured_at: DateTime<Utc>,
    pub indoor_c: f64,
    pub tank_c: f64,
    pub power_w: Option<f64>,
    pub created_at: String,
}

fn within(
    field: &'static str,
    v: f64,
    range: (f64, f64),
    unit: &str,
) -> Result<f64, MeasurementError> {
    if v.is_finite() && (range.0..=range.1).contains(&v) {
        Ok(v)
    } else {
        Err(MeasurementError {
            field,
            detail: format!("{v} {unit} is outside {}..{} {unit}", range.0, range.1),
        })
    }
}

impl Measurement {
    /// The checked measurement of a reading of building `building_id`, received `now`.
    pub fn new(
        id: String,
        building_id: String,
        reading: Reading,
        now: DateTime<Utc>,
        created_at: String,
    ) -> Result<Self, MeasurementError> {
        let Reading {
            measured_at,
            indoor_c,
            tank_c,
            power_w,
        } = reading;
        if (measured_at - now).num_seconds() > MAX_CLOCK_SKEW_S {
            return Err(MeasurementError {
                field: "measured_at",
                detail: format!("{} lies in the future", measured_at.to_rfc3339()),
            });
        }
        Ok(Self {
            id,
            building_id,
            measured_at,
            indoor_c: within("indoor_c", indoor_c, INDOOR_RANGE_C, "°C")?,
            tank_c: within("tank_c", tank_c, TANK_RANGE_C, "°C")?,
            power_w: power_w
                .map(|p| within("power_w", p, POWER_RANGE_W, "W"))
                .transpose()?,
            created_at,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_outside_their_ranges_and_future_stamps_name_the_field() {
        let now = Utc::now();
        let make = |at: DateTime<Utc>, indoor: f64, tank: f64, power: Option<f64>| {
            let reading = Reading {
                measured_at: at,
                indoor_c: indoor,
                tank_c: tank,
                power_w: power,
            };
            Measurement::new("m".into(), "b".into(), reading, now, String::new())
        };
        assert!(make(now, 20.5, 40.0, Some(1500.0)).is_ok());
        assert_eq!(
            make(now, f64::NAN, 40.0, None).unwrap_err().field,
            "indoor_c"
        );
        assert_eq!(make(now, 20.0, 120.0, None).unwrap_err().field, "tank_c");
        assert_eq!(
            make(now, 20.0, 40.0, Some(-5.0)).unwrap_err().field,
            "power_w"
        );
        let later = now + chrono::Duration::hours(1);
        assert_eq!(
            make(later, 20.0, 40.0, None).unwrap_err().field,
            "measured_at"
        );
    }
}
