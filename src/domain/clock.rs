//! The service's clock: the system's, or one shifted to start at a chosen instant (so tests and
//! demonstrations can make "tomorrow" a winter day). Business decisions — a request's or an offer's
//! expiry, a measurement from the future — read it; stored timestamps keep the system time.

use chrono::{DateTime, Duration, Utc};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Clock {
    offset_ms: i64,
}

impl Clock {
    /// The system clock.
    pub fn system() -> Self {
        Self::default()
    }

    /// A clock that reads `now` at this moment and runs on from there.
    pub fn starting_at(now: DateTime<Utc>) -> Self {
        Self {
            offset_ms: (now - Utc::now()).num_milliseconds(),
        }
    }

    pub fn now(&self) -> DateTime<Utc> {
        Utc::now() + Duration::milliseconds(self.offset_ms)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_shifted_clock_starts_at_its_instant_and_runs_on() {
        let start: DateTime<Utc> = "2027-01-14T12:00:00Z".parse().unwrap();
        let clock = Clock::starting_at(start);
        let now = clock.now();
        assert!(now >= start - Duration::seconds(1) && now < start + Duration::seconds(5));
        assert!((Clock::system().now() - Utc::now()).num_seconds().abs() < 2);
    }
}
