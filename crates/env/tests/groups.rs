//! The runs of several houses stepped together ([`run_groups_until`]) move exactly as each
//! house's runs alone ([`run_together_until`]), whatever else is in the batch and wherever each
//! group stops.

use std::sync::Arc;

use chrono::NaiveDate;
use heatflex_env::flex::CongestedPtu;
use heatflex_env::{
    Action, BatchController, CongestionSchedule, ControllerError, EachRun, Forecast, GuardRule,
    GuardSettings, GuardedBatch, Mode, Observation, Period, Rbc, RunGroup, RunOptions, RunOutcome,
    RunState, ScheduleSpec, run_groups_until, run_together_until,
};
use heatflex_house::{Dataset, HouseParams, NativePlant};

/// Answers requests from the observation alone, for any number of runs at once.
struct Responsive;

impl BatchController for Responsive {
    fn name(&self) -> &str {
        "responsive"
    }

    fn act_batch(
        &mut self,
        observations: &[Observation],
        actions: &mut Vec<Action>,
    ) -> Result<(), ControllerError> {
        actions.clear();
        actions.extend(observations.iter().map(|obs| {
            let (offset, pump) = if obs.flex_req_signal > 0.5 {
                (0, 0)
            } else if obs.temp_indoor < 21.0 {
                (6, 10)
            } else {
                (3, 5)
            };
            Action::new(offset, pump).unwrap()
        }));
        Ok(())
    }

    fn memoryless(&self) -> bool {
        true
    }
}

const PTU_S: i64 = 900;

fn period() -> Period {
    let day: NaiveDate = "2024-01-15".parse().unwrap();
    Period::from_dates(day, day.succ_opt().unwrap()).unwrap()
}

/// Evening requests to hold consumption low, 17:00–21:00.
fn schedule(period: Period) -> CongestionSchedule {
    let mut schedule = CongestionSchedule::none(period.start_s, period.end_s, PTU_S);
    schedule.congested = (68..84)
        .map(|index| CongestedPtu {
            index,
            min_energy_kwh: 0.0,
            max_energy_kwh: 0.1,
        })
        .collect();
    schedule
}

/// A house's two options: one inside the delivery guard, one without.
fn house(
    data: &Dataset,
    params: HouseParams,
) -> (Vec<RunState<NativePlant>>, Vec<Option<GuardRule>>) {
    let period = period();
    let run = || {
        let options = RunOptions {
            mode: Mode::Comfort,
            schedule: ScheduleSpec::Fixed(schedule(period)),
            forecast: Some(Forecast {
                start_s: period.start_s,
                ptu_s: PTU_S,
                energy_kwh: vec![0.6; 96],
            }),
            keep_trace: true,
        };
        let plant =
            NativePlant::new(params, Arc::clone(&data.weather), period.start_s as f64).unwrap();
        RunState::start(plant, &data.signals, &params, period, options).unwrap()
    };
    let rule = GuardRule::new(params, GuardSettings::default(), schedule(period));
    (vec![run(), run()], vec![Some(rule), None])
}

fn houses() -> Vec<HouseParams> {
    let base = HouseParams::default();
    let leaky = HouseParams {
        transmission_w_per_k: base.transmission_w_per_k * 1.3,
        ..base
    };
    let small_tank = HouseParams {
        tank_volume_m3: base.tank_volume_m3 * 0.6,
        ..base
    };
    vec![base, leaky, small_tank]
}

fn outcomes(runs: Vec<RunState<NativePlant>>) -> Vec<RunOutcome> {
    runs.into_iter().map(RunState::outcome).collect()
}

/// Where each house's runs stop: the first after 100 steps, the others at the day's end.
fn stop_after(group: usize) -> usize {
    if group == 0 { 100 } else { usize::MAX }
}

#[test]
fn houses_stepped_together_each_move_as_alone_and_stop_where_told() {
    let data = Dataset::embedded().unwrap();
    let alone: Vec<Vec<RunOutcome>> = houses()
        .into_iter()
        .enumerate()
        .map(|(g, params)| {
            let (mut runs, rules) = house(&data, params);
            let mut policy: Box<dyn BatchController> = if g == 2 {
                Box::new(EachRun(vec![
                    Box::new(Rbc::default()),
                    Box::new(Rbc::default()),
                ]))
            } else {
                Box::new(Responsive)
            };
            let mut batch = GuardedBatch {
                inner: policy.as_mut(),
                rules,
            };
            run_together_until(&mut runs, &mut batch, |runs| {
                runs[0].steps_done() >= stop_after(g)
            })
            .unwrap();
            outcomes(runs)
        })
        .collect();

    // The first two houses share one batch controller (one call per step for both); the third
    // has its own, a controller with state.
    let mut groups: Vec<RunGroup<NativePlant>> = houses()
        .into_iter()
        .enumerate()
        .map(|(g, params)| {
            let (runs, rules) = house(&data, params);
            RunGroup {
                runs,
                controller: usize::from(g == 2),
                rules,
            }
        })
        .collect();
    let mut controllers: Vec<Box<dyn BatchController>> = vec![
        Box::new(Responsive),
        Box::new(EachRun(vec![
            Box::new(Rbc::default()),
            Box::new(Rbc::default()),
        ])),
    ];
    let mut asked = vec![0usize; 3];
    run_groups_until(&mut groups, &mut controllers, |g, runs| {
        asked[g] += 1;
        runs[0].steps_done() >= stop_after(g)
    })
    .unwrap();
    assert_eq!(
        asked,
        vec![100, 288, 288],
        "each group asked after each of its steps"
    );
    for (g, (group, alone)) in groups.into_iter().zip(alone).enumerate() {
        assert_eq!(group.runs[0].steps_done(), stop_after(g).min(288));
        let together = outcomes(group.runs);
        assert_eq!(together, alone, "house {g}");
        assert_eq!(together[0].trace.len(), stop_after(g).min(288));
    }
}

#[test]
fn a_controller_with_state_serves_one_group_only() {
    let data = Dataset::embedded().unwrap();
    let mut groups: Vec<RunGroup<NativePlant>> = houses()[..2]
        .iter()
        .map(|&params| {
            let (runs, _) = house(&data, params);
            RunGroup {
                runs,
                controller: 0,
                rules: Vec::new(),
            }
        })
        .collect();
    let mut controllers: Vec<Box<dyn BatchController>> = vec![Box::new(EachRun(vec![
        Box::new(Rbc::default()),
        Box::new(Rbc::default()),
    ]))];
    let err = run_groups_until(&mut groups, &mut controllers, |_, _| false).unwrap_err();
    assert!(err.to_string().contains("cannot serve two groups"), "{err}");
    assert_eq!(groups[0].runs[0].steps_done(), 0, "nothing moved");
}
