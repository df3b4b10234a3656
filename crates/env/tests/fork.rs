//! A run forked part-way, with requests added that have not begun, is the run that had them from
//! the start.

use std::sync::Arc;

use chrono::NaiveDate;
use heatflex_env::flex::CongestedPtu;
use heatflex_env::{
    Action, CongestionSchedule, Controller, ControllerError, Forecast, Mode, Observation, Period,
    RunOptions, RunState, ScheduleSpec,
};
use heatflex_house::{Dataset, HouseParams, NativePlant};

/// Answers requests from the observation alone: the lowest offset with the pump off inside a
/// requested PTU, the highest offset when the house is below 21 °C, otherwise the middle.
struct Responsive;

impl Controller for Responsive {
    fn name(&self) -> &str {
        "responsive"
    }

    fn act(&mut self, obs: &Observation) -> Result<Action, ControllerError> {
        let (offset, pump) = if obs.flex_req_signal > 0.5 {
            (0, 0)
        } else if obs.temp_indoor < 21.0 {
            (6, 10)
        } else {
            (3, 5)
        };
        Ok(Action::new(offset, pump).unwrap())
    }

    fn memoryless(&self) -> bool {
        true
    }
}

const PTU_S: i64 = 900;

fn setup() -> (Dataset, HouseParams, Period) {
    let day: NaiveDate = "2024-01-15".parse().unwrap();
    let next = day.succ_opt().unwrap();
    let period = Period::from_dates(day, next).unwrap();
    (Dataset::embedded().unwrap(), HouseParams::default(), period)
}

fn options(period: Period, congested: &[CongestedPtu]) -> RunOptions {
    let mut schedule = CongestionSchedule::none(period.start_s, period.end_s, PTU_S);
    schedule.congested = congested.to_vec();
    RunOptions {
        mode: Mode::Comfort,
        schedule: ScheduleSpec::Fixed(schedule),
        forecast: Some(Forecast {
            start_s: period.start_s,
            ptu_s: PTU_S,
            energy_kwh: vec![0.6; 96],
        }),
        keep_trace: true,
    }
}

fn requests(first: usize, count: usize) -> Vec<CongestedPtu> {
    (first..first + count)
        .map(|index| CongestedPtu {
            index,
            min_energy_kwh: 0.0,
            max_energy_kwh: 0.1,
        })
        .collect()
}

#[test]
fn a_fork_at_the_first_requested_ptu_is_the_run_with_the_requests_from_the_start() {
    let (data, params, period) = setup();
    let plant = || NativePlant::new(params, Arc::clone(&data.weather), period.start_s as f64);
    let asked = requests(68, 16);
    let whole = RunState::start(
        plant().unwrap(),
        &data.signals,
        &params,
        period,
        options(period, &asked),
    )
    .unwrap()
    .finish(&mut Responsive)
    .unwrap();

    let mut shared = RunState::start(
        plant().unwrap(),
        &data.signals,
        &params,
        period,
        options(period, &[]),
    )
    .unwrap();
    let step = 68 * PTU_S as usize / 300;
    shared.advance(&mut Responsive, step).unwrap();
    assert_eq!(shared.steps_done(), step);
    let forked = shared
        .fork(&asked)
        .unwrap()
        .finish(&mut Responsive)
        .unwrap();
    assert_eq!(forked, whole);
    // The requests changed the run: the fork did not simply continue without them.
    let without = shared.finish(&mut Responsive).unwrap();
    assert_ne!(without.kpis, whole.kpis);
    assert_eq!(whole.ptu_outcomes.len(), 16);
}

#[test]
fn a_fork_refuses_a_request_for_a_ptu_that_has_begun() {
    let (data, params, period) = setup();
    let plant = NativePlant::new(params, Arc::clone(&data.weather), period.start_s as f64).unwrap();
    let mut state =
        RunState::start(plant, &data.signals, &params, period, options(period, &[])).unwrap();
    // One control step into PTU 68.
    state.advance(&mut Responsive, 68 * 3 + 1).unwrap();
    let refused = state.fork(&requests(68, 2)).err().unwrap();
    assert!(refused.to_string().contains("PTU 68 started"), "{refused}");
    assert!(state.fork(&requests(69, 2)).is_ok());
    let outside = state.fork(&requests(96, 1)).err().unwrap();
    assert!(outside.to_string().contains("outside"), "{outside}");
    let twice = [requests(70, 1), requests(70, 1)].concat();
    let refused = state.fork(&twice).err().unwrap();
    assert!(refused.to_string().contains("twice"), "{refused}");
    let forked = state.fork(&requests(69, 2)).unwrap();
    let again = forked.fork(&requests(70, 1)).err().unwrap();
    assert!(again.to_string().contains("already"), "{again}");
}
