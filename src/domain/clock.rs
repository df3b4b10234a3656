//! The service's clock: the system's, or one that starts at a chosen instant and runs on at a
//! chosen speed (so tests and demonstrations can make "tomorrow" a winter day, and run it in
//! minutes). Business decisions — a request's or an offer's expiry, a measurement from the future,
//! the plan a gateway runs — read it, and so do the service's timers: leases of jobs, received
//! messages and the outbox, and UFTP delivery retries. Stored record timestamps (`created_at`,
//! `updated_at`) and UFTP message TimeStamps keep the system time.

use chrono::{DateTime, Duration, Utc};

/// The fastest a clock may run: a day in two minutes.
pub const MAX_SPEED: f64 = 720.0;

/// The shortest system time a fast clock makes a lease last (a shorter setting stays as short): a
/// worker whose runtime or database stalls for a second must not lose live work to another worker
/// (at 720×, a 30-s lease of clock time would be 42 ms).
pub const MIN_REAL_LEASE: std::time::Duration = std::time::Duration::from_secs(2);

#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Clock {
    /// The system instant at which the clock read `anchor_ms` (ms since the epoch; both 0 for the
    /// system clock).
    real_anchor_ms: i64,
    anchor_ms: i64,
    /// Clock seconds per system second (`0` stands for 1, so that the default is the system clock).
    speed: f64,
}

impl Clock {
    /// The system clock.
    pub fn system() -> Self {
        Self::default()
    }

    /// A clock that reads `now` at this moment and runs on from there.
    pub fn starting_at(now: DateTime<Utc>) -> Self {
        Self::anchored(Utc::now(), now, 1.0)
    }

    /// A clock that read `reads` at the system instant `at` and runs `speed` times as fast as the
    /// system clock (0 < speed ≤ [`MAX_SPEED`]).
    pub fn anchored(at: DateTime<Utc>, reads: DateTime<Utc>, speed: f64) -> Self {
        Self {
            real_anchor_ms: at.timestamp_millis(),
            anchor_ms: reads.timestamp_millis(),
            speed: if speed == 1.0 { 0.0 } else { speed },
        }
    }

    pub fn speed(&self) -> f64 {
        if self.speed == 0.0 { 1.0 } else { self.speed }
    }

    /// The time this clock reads at the system instant `real`.
    pub fn at(&self, real: DateTime<Utc>) -> DateTime<Utc> {
        let elapsed_ms = (real.timestamp_millis() - self.real_anchor_ms) as f64;
        let ms = self.anchor_ms + (elapsed_ms * self.speed()).round() as i64;
        DateTime::from_timestamp_millis(ms).unwrap_or(real)
    }

    pub fn now(&self) -> DateTime<Utc> {
        self.at(Utc::now())
    }

    /// The system time a span of this clock's time takes.
    pub fn real_duration(&self, clock_time: Duration) -> std::time::Duration {
        let ms = clock_time.num_milliseconds().max(0) as f64 / self.speed();
        std::time::Duration::from_millis(ms.round() as u64)
    }

    /// [`Clock::real_duration`] of a span given as a `std` duration (timer settings).
    pub fn real_span(&self, clock_time: std::time::Duration) -> std::time::Duration {
        clock_time.div_f64(self.speed())
    }

    /// A lease of `wanted` of this clock's time, lengthened where the clock's speed would make it
    /// last less than `wanted` or [`MIN_REAL_LEASE`] of system time, whichever is shorter.
    pub fn lease_span(&self, wanted: std::time::Duration) -> std::time::Duration {
        wanted.max(wanted.min(MIN_REAL_LEASE).mul_f64(self.speed()))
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

    #[test]
    fn a_fast_clock_runs_at_its_speed_from_its_anchor() {
        let real: DateTime<Utc> = "2026-12-21T10:00:00Z".parse().unwrap();
        let start: DateTime<Utc> = "2024-01-15T00:00:00Z".parse().unwrap();
        let clock = Clock::anchored(real, start, 720.0);
        assert_eq!(clock.at(real), start);
        assert_eq!(
            clock.at(real + Duration::minutes(2)),
            start + Duration::hours(24)
        );
        assert_eq!(
            clock.real_duration(Duration::minutes(5)),
            std::time::Duration::from_millis(417)
        );
        assert_eq!(
            Clock::anchored(real, start, 1.0),
            Clock::anchored(real, start, 1.0)
        );
        assert_eq!(Clock::system().speed(), 1.0);
    }

    #[test]
    fn leases_run_on_the_clock_but_never_under_two_real_seconds() {
        let real: DateTime<Utc> = "2026-12-21T10:00:00Z".parse().unwrap();
        let start: DateTime<Utc> = "2024-01-15T00:00:00Z".parse().unwrap();
        let secs = std::time::Duration::from_secs;
        let fast = Clock::anchored(real, start, 60.0);
        assert_eq!(
            fast.lease_span(secs(30)),
            secs(120),
            "30 s at 60× is 0.5 s: held 2 s"
        );
        assert_eq!(
            fast.lease_span(secs(600)),
            secs(600),
            "10 min at 60× is 10 s"
        );
        assert_eq!(fast.real_span(secs(600)), secs(10));
        assert_eq!(
            fast.lease_span(secs(1)),
            secs(60),
            "a 1-s setting lasts 1 s"
        );
        assert_eq!(Clock::system().lease_span(secs(30)), secs(30));
        assert_eq!(Clock::system().lease_span(secs(1)), secs(1));
    }
}
