//! `scripts/operate-demo.sh` end to end: a server on a fast clock, three emulated houses (the
//! third refusing every instruction), a DSO request and an order for the evening, the evening run
//! and the order's delivery table.

mod common;

use std::process::Command;

#[test]
fn operate_demo_script_end_to_end() {
    let out = Command::new(common::root().join("scripts/operate-demo.sh"))
        .env("HEATFLEX_BIN", env!("CARGO_BIN_EXE_heatflex"))
        .env("REFUSE", "1")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("(refuses every instruction)"), "{stdout}");
    assert!(stdout.contains("the evening runs"), "{stdout}");
    // The table has every requested ISP with a measurement, and the refusing house is named.
    for isp in 69..=84 {
        let row = stdout
            .lines()
            .find(|l| l.split_whitespace().next() == Some(&isp.to_string()))
            .unwrap_or_else(|| panic!("ISP {isp} missing from\n{stdout}"));
        assert!(
            row.contains("yes") && !row.trim_end().ends_with('-'),
            "{row}"
        );
    }
    assert!(
        stdout.contains("did not follow: rejected"),
        "the third house refused: {stdout}"
    );
    let shares = stdout
        .lines()
        .find(|l| l.starts_with("isps_delivered_share"))
        .unwrap_or_else(|| panic!("no shares in\n{stdout}"));
    let share: f64 = shares
        .split_whitespace()
        .nth(1)
        .unwrap()
        .trim_end_matches(',')
        .parse()
        .unwrap();
    assert!((0.0..=1.0).contains(&share), "{shares}");
    // The two houses that follow are already held off: they cannot make up for the third, and
    // the projected delivery raises the alert.
    let alerts = stdout
        .lines()
        .find_map(|l| {
            l.strip_prefix(
                "deliveries at risk (projected under 80 %, the operator tells the DSO): ",
            )
        })
        .unwrap_or_else(|| panic!("no alert count in\n{stdout}"));
    assert!(
        share < 0.8 && alerts.parse::<u64>().unwrap() >= 1,
        "{shares}; {alerts} alerts"
    );
}
