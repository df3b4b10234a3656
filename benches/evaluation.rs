//! A full Jan–Mar evaluation of the RBC and the six policies (baseline runs, and request runs
//! for the three flexibility policies): wall time (median of 3) and building-seasons per second.
//! Uses the shipped policies.

#[path = "../tests/common/mod.rs"]
mod common;

use std::time::Instant;

use heatflex::controllers::Controllers;
use heatflex::evaluation::{self, DailyWindow, EvaluationSpec};
use heatflex_house::{Dataset, HouseParams};

fn main() {
    let dir = common::shipped_policies();
    let controllers = Controllers::discover(Some(&dir)).unwrap();
    let mut policies = vec!["rbc".to_owned()];
    policies.extend(heatflex::report::EXPECTED.iter().map(|s| s.to_string()));
    let spec = EvaluationSpec {
        policies,
        start: "2024-01-01".parse().unwrap(),
        end: "2024-04-01".parse().unwrap(),
        window: DailyWindow::STUDY,
        params: HouseParams::default(),
    };
    let data = Dataset::embedded().unwrap();
    let mut times = Vec::new();
    let mut seasons = 0;
    for _ in 0..3 {
        let t = Instant::now();
        let r = evaluation::evaluate(&data, &controllers, &spec, |_| true).unwrap();
        times.push(t.elapsed().as_secs_f64());
        seasons = r
            .policies
            .iter()
            .map(|p| if p.flexibility { 2 } else { 1 })
            .sum::<usize>();
    }
    times.sort_by(f64::total_cmp);
    let median = times[1];
    println!("policies: {}", dir.display());
    println!(
        "Jan–Mar evaluation, RBC + 6 policies ({seasons} building-seasons of 26,208 control steps): median {median:.2} s (runs {:.2}/{:.2}/{:.2} s), {:.2} building-seasons/s",
        times[0],
        times[1],
        times[2],
        seasons as f64 / median
    );
}
