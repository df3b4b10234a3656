//! Flexibility inputs of the environment: congestion schedules (PTUs with allowed bounds), the
//! D-prognosis they are measured against, the observations they produce and the flexibility KPIs.
//!
//! Conventions (`docs/env.md`): energies are per PTU in kWh; `forecast_diff` = forecast energy
//! − actual energy (positive = the house used less than forecast); `flex_limit_min/max` bound
//! `forecast_diff` at the end of the PTU, so a request to consume at most 0.5 kWh in an hour
//! whose forecast is 1.2 kWh has limits [0.7, 1.2].

use serde::Serialize;

use crate::observation::FlexInputs;

/// One congested PTU: the allowed range of the house's electric energy in it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct CongestedPtu {
    /// Index of the PTU from the start of the schedule.
    pub index: usize,
    /// Allowed energy range in the PTU (kWh): absolute bounds of the demand.
    pub min_energy_kwh: f64,
    pub max_energy_kwh: f64,
}

/// A congestion schedule over a period: PTUs of fixed length from `start_s`, some of them
/// congested with bounds on the demand.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CongestionSchedule {
    pub start_s: i64,
    pub ptu_s: i64,
    pub ptus: usize,
    /// Congested PTUs, by index (sorted, unique).
    pub congested: Vec<CongestedPtu>,
}

/// The study's evaluation schedule: every day 15:00–22:00, hourly PTUs, 0–500 Wh per hour.
pub const STUDY_WINDOW_START_H: usize = 15;
pub const STUDY_WINDOW_END_H: usize = 22;
pub const STUDY_MAX_KWH_PER_H: f64 = 0.5;

impl CongestionSchedule {
    /// No congestion at all.
    pub fn none(start_s: i64, end_s: i64, ptu_s: i64) -> Self {
        Self {
            start_s,
            ptu_s,
            ptus: ((end_s - start_s) / ptu_s) as usize,
            congested: Vec::new(),
        }
    }

    /// The study's fixed daily window (`start_s` must be a day's start).
    pub fn study(start_s: i64, end_s: i64) -> Self {
        let mut s = Self::none(start_s, end_s, 3600);
        s.congested = (0..s.ptus)
            .filter(|i| (STUDY_WINDOW_START_H..STUDY_WINDOW_END_H).contains(&(i % 24)))
            .map(|index| CongestedPtu {
                index,
                min_energy_kwh: 0.0,
                max_energy_kwh: STUDY_MAX_KWH_PER_H,
            })
            .collect();
        s
    }

    /// A random schedule for training, reproducible from `seed`: on each day, with probability
    /// ½, one window of 1–6 hourly PTUs starting between 06:00 and 22:00; with probability ⅔ a
    /// request to consume less (demand capped at 0, 0.25, 0.5, 0.75 or 1 kWh/h), otherwise to
    /// consume more (at least 2, 2.5 or 3 kWh/h, at most 3.5 kWh/h).
    pub fn random(start_s: i64, end_s: i64, seed: u64) -> Self {
        let mut rng = SplitMix64(seed);
        let mut s = Self::none(start_s, end_s, 3600);
        let days = s.ptus / 24;
        for day in 0..days {
            if rng.below(2) == 0 {
                continue;
            }
            let start_h = 6 + rng.below(17) as usize;
            let len = 1 + rng.below(6) as usize;
            let (min, max) = if rng.below(3) < 2 {
                (0.0, 0.25 * rng.below(5) as f64)
            } else {
                (2.0 + 0.5 * rng.below(3) as f64, 3.5)
            };
            for h in start_h..(start_h + len).min(24) {
                s.congested.push(CongestedPtu {
                    index: day * 24 + h,
                    min_energy_kwh: min,
                    max_energy_kwh: max,
                });
            }
        }
        s
    }

    /// The congested PTU with this index, if any.
    pub fn congested_ptu(&self, index: usize) -> Option<&CongestedPtu> {
        self.congested
            .binary_search_by_key(&index, |p| p.index)
            .ok()
            .map(|i| &self.congested[i])
    }
}

/// SplitMix64 (Steele, Lea & Flood 2014): small, fast, and the same on every platform.
#[derive(Debug, Clone)]
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in 0..n.
    pub fn below(&mut self, n: u64) -> u64 {
        self.next_u64() % n
    }
}

/// A D-prognosis: the forecast electric energy of each PTU (kWh), from `start_s`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Forecast {
    pub start_s: i64,
    pub ptu_s: i64,
    pub energy_kwh: Vec<f64>,
}

/// The outcome of one requested PTU.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PtuOutcome {
    pub index: usize,
    pub forecast_kwh: f64,
    pub actual_kwh: f64,
    /// forecast − actual.
    pub deviation_kwh: f64,
    pub limit_min_kwh: f64,
    pub limit_max_kwh: f64,
    pub inside: bool,
}

/// Flexibility KPIs (SPEC §4–5).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct FlexKpis {
    /// Requested (congested) PTUs in the run.
    pub flex_requested_ptus: usize,
    /// Share of requested PTUs whose deviation from the forecast lay inside the bounds.
    pub flex_response_rate: f64,
    /// Total flexibility activated (kWh): |forecast − actual| summed over requested PTUs answered
    /// inside the bounds; deviations outside the bounds or outside requested PTUs count nothing.
    pub flex_activated_kwh: f64,
    /// The part of it that reduced demand (kWh).
    pub flex_activated_down_kwh: f64,
    /// The part of it that increased demand (kWh).
    pub flex_activated_up_kwh: f64,
}

/// Follows the run through the PTUs: produces the flexibility observations and records outcomes.
#[derive(Debug, Clone)]
pub struct FlexTracker {
    schedule: CongestionSchedule,
    forecast: Option<Forecast>,
    ptu: usize,
    ptu_start_energy_j: f64,
    outcomes: Vec<PtuOutcome>,
    /// Energy per PTU of this run (kWh): what a D-prognosis made from this run would say.
    realised_kwh: Vec<f64>,
}

impl FlexTracker {
    pub fn new(schedule: CongestionSchedule, forecast: Option<Forecast>) -> Self {
        let ptus = schedule.ptus;
        Self {
            schedule,
            forecast,
            ptu: 0,
            ptu_start_energy_j: 0.0,
            outcomes: Vec::new(),
            realised_kwh: Vec::with_capacity(ptus),
        }
    }

    pub fn schedule(&self) -> &CongestionSchedule {
        &self.schedule
    }

    fn forecast_kwh(&self, index: usize) -> f64 {
        self.forecast
            .as_ref()
            .and_then(|f| f.energy_kwh.get(index).copied())
            .unwrap_or(0.0)
    }

    /// Limits on `forecast_diff` of a congested PTU.
    fn limits(&self, ptu: &CongestedPtu) -> (f64, f64) {
        let f = self.forecast_kwh(ptu.index);
        (f - ptu.max_energy_kwh, f - ptu.min_energy_kwh)
    }

    /// Adds requests to the schedule part-way through a run, at time `now_s`: each must be for
    /// a PTU of the schedule that starts at or after `now_s` and is not yet requested, so the run
    /// so far is the one it would have been with them from the start (nothing before them
    /// depends on a later request). On an error the schedule is left as it was.
    pub fn add_requests(&mut self, requests: &[CongestedPtu], now_s: f64) -> Result<(), String> {
        let mut added = requests.to_vec();
        added.sort_by_key(|p| p.index);
        if let Some(w) = added.windows(2).find(|w| w[0].index == w[1].index) {
            return Err(format!("PTU {} is requested twice", w[0].index));
        }
        for r in &added {
            let start_s =
                self.schedule.start_s as f64 + (r.index * self.schedule.ptu_s as usize) as f64;
            if r.index >= self.schedule.ptus {
                return Err(format!(
                    "PTU {} is outside the schedule's {} PTUs",
                    r.index, self.schedule.ptus
                ));
            }
            if start_s < now_s - 1e-6 {
                return Err(format!(
                    "PTU {} started at {start_s} s, before the fork at {now_s} s",
                    r.index
                ));
            }
            if self.schedule.congested_ptu(r.index).is_some() {
                return Err(format!("PTU {} is already requested", r.index));
            }
        }
        self.schedule.congested.extend(added);
        self.schedule.congested.sort_by_key(|p| p.index);
        Ok(())
    }

    /// Starts tracking at the run's first instant with the plant's cumulative energy.
    pub fn start(&mut self, energy_j: f64) {
        self.ptu = 0;
        self.ptu_start_energy_j = energy_j;
        self.outcomes.clear();
        self.realised_kwh.clear();
    }

    /// Advances to time `t_s` with the plant's cumulative electric energy `energy_j`, closing the
    /// PTUs that ended, and returns the observation for the control step that starts at `t_s`
    /// (and the reward's inputs).
    pub fn observe(&mut self, t_s: f64, energy_j: f64) -> FlexInputs {
        let s = &self.schedule;
        let elapsed = t_s - s.start_s as f64;
        let index = (elapsed / s.ptu_s as f64).floor().max(0.0) as usize;
        while self.ptu < index && self.ptu < s.ptus {
            // The PTU closed exactly at a control-step boundary (PTUs are whole control steps).
            let actual = (energy_j - self.ptu_start_energy_j) / 3.6e6;
            self.realised_kwh.push(actual);
            if let Some(p) = self.schedule.congested_ptu(self.ptu).copied() {
                let (lo, hi) = self.limits(&p);
                let forecast = self.forecast_kwh(p.index);
                let deviation = forecast - actual;
                self.outcomes.push(PtuOutcome {
                    index: p.index,
                    forecast_kwh: forecast,
                    actual_kwh: actual,
                    deviation_kwh: deviation,
                    limit_min_kwh: lo,
                    limit_max_kwh: hi,
                    inside: (lo - 1e-9..=hi + 1e-9).contains(&deviation),
                });
            }
            self.ptu += 1;
            self.ptu_start_energy_j = energy_j;
        }
        if index >= s.ptus {
            return FlexInputs::default();
        }
        let fraction = (elapsed - index as f64 * s.ptu_s as f64) / s.ptu_s as f64;
        self.inputs_for(index, fraction, energy_j)
    }

    /// The flexibility status at the end of a control step (`step_start_s` .. `t_end_s`), before
    /// its PTU is closed: what the step's reward judges. `ptu_fraction` is 1 when the step ends
    /// the PTU.
    pub fn step_status(&self, step_start_s: f64, t_end_s: f64, energy_j: f64) -> FlexInputs {
        let s = &self.schedule;
        let index = ((step_start_s - s.start_s as f64) / s.ptu_s as f64)
            .floor()
            .max(0.0) as usize;
        if index >= s.ptus || index != self.ptu {
            return FlexInputs::default();
        }
        let ptu_start = s.start_s as f64 + index as f64 * s.ptu_s as f64;
        let fraction = ((t_end_s - ptu_start) / s.ptu_s as f64).min(1.0);
        self.inputs_for(index, fraction, energy_j)
    }

    fn inputs_for(&self, index: usize, fraction: f64, energy_j: f64) -> FlexInputs {
        let actual = (energy_j - self.ptu_start_energy_j) / 3.6e6;
        // Without a D-prognosis there is nothing to deviate from.
        let forecast_diff = match self.forecast {
            Some(_) => self.forecast_kwh(index) * fraction - actual,
            None => 0.0,
        };
        match self.schedule.congested_ptu(index).copied() {
            Some(p) => {
                let (lo, hi) = self.limits(&p);
                FlexInputs {
                    request: true,
                    limit_min_kwh: lo,
                    limit_max_kwh: hi,
                    forecast_diff_kwh: forecast_diff,
                    ptu_fraction: fraction,
                }
            }
            None => FlexInputs {
                forecast_diff_kwh: forecast_diff,
                ptu_fraction: fraction,
                ..FlexInputs::default()
            },
        }
    }

    /// Outcomes of the requested PTUs closed so far.
    pub fn outcomes(&self) -> &[PtuOutcome] {
        &self.outcomes
    }

    /// Electric energy of every closed PTU (kWh): the D-prognosis this run makes.
    pub fn realised(&self) -> Forecast {
        Forecast {
            start_s: self.schedule.start_s,
            ptu_s: self.schedule.ptu_s,
            energy_kwh: self.realised_kwh.clone(),
        }
    }

    pub fn kpis(&self) -> FlexKpis {
        flex_kpis(&self.outcomes)
    }
}

/// Flexibility KPIs of a set of requested-PTU outcomes.
pub fn flex_kpis(outcomes: &[PtuOutcome]) -> FlexKpis {
    let requested = outcomes.len();
    let inside: Vec<&PtuOutcome> = outcomes.iter().filter(|o| o.inside).collect();
    let down: f64 = inside.iter().map(|o| o.deviation_kwh.max(0.0)).sum();
    let up: f64 = inside.iter().map(|o| (-o.deviation_kwh).max(0.0)).sum();
    FlexKpis {
        flex_requested_ptus: requested,
        flex_response_rate: if requested > 0 {
            inside.len() as f64 / requested as f64
        } else {
            0.0
        },
        flex_activated_kwh: down + up,
        flex_activated_down_kwh: down,
        flex_activated_up_kwh: up,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn study_schedule_is_daily_15_to_22() {
        let s = CongestionSchedule::study(0, 2 * 86_400);
        assert_eq!(s.ptus, 48);
        let hours: Vec<usize> = s.congested.iter().map(|p| p.index).collect();
        assert_eq!(
            hours,
            vec![15, 16, 17, 18, 19, 20, 21, 39, 40, 41, 42, 43, 44, 45]
        );
        assert!(
            s.congested
                .iter()
                .all(|p| p.max_energy_kwh == 0.5 && p.min_energy_kwh == 0.0)
        );
    }

    #[test]
    fn random_schedules_are_reproducible_and_vary() {
        let a = CongestionSchedule::random(0, 120 * 86_400, 7);
        let b = CongestionSchedule::random(0, 120 * 86_400, 7);
        let c = CongestionSchedule::random(0, 120 * 86_400, 8);
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert!(a.congested.len() > 100, "{}", a.congested.len());
        assert!(a.congested.windows(2).all(|w| w[0].index < w[1].index));
        assert!(
            a.congested.iter().any(|p| p.min_energy_kwh > 0.0),
            "some up-requests"
        );
    }

    #[test]
    fn tracker_scores_ptus() {
        // Two hourly PTUs, the second congested with 0..0.5 kWh; forecast 1.0 kWh each.
        let mut schedule = CongestionSchedule::none(0, 7200, 3600);
        schedule.congested.push(CongestedPtu {
            index: 1,
            min_energy_kwh: 0.0,
            max_energy_kwh: 0.5,
        });
        let forecast = Forecast {
            start_s: 0,
            ptu_s: 3600,
            energy_kwh: vec![1.0, 1.0],
        };
        let mut t = FlexTracker::new(schedule, Some(forecast));
        t.start(0.0);
        let first = t.observe(0.0, 0.0);
        assert!(!first.request);
        // Half-way through PTU 0 the house has used 0.2 kWh: forecast_diff = 0.5 − 0.2.
        let mid = t.observe(1800.0, 0.2 * 3.6e6);
        assert!((mid.forecast_diff_kwh - 0.3).abs() < 1e-12);
        let second = t.observe(3600.0, 1.1 * 3.6e6);
        assert!(second.request);
        assert_eq!((second.limit_min_kwh, second.limit_max_kwh), (0.5, 1.0));
        // 0.4 kWh in the congested hour: deviation 0.6, inside [0.5, 1.0].
        t.observe(7200.0, 1.5 * 3.6e6);
        let k = t.kpis();
        assert_eq!(k.flex_requested_ptus, 1);
        assert_eq!(k.flex_response_rate, 1.0);
        assert!((k.flex_activated_kwh - 0.6).abs() < 1e-9);
        assert!((t.realised().energy_kwh[0] - 1.1).abs() < 1e-12);
    }
}
