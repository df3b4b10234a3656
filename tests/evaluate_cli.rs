//! `heatflex evaluate`: its KPI table is the `simulate` command's for the same period, with and
//! without requests; it writes the report, the tables and the results.

mod common;

use std::process::Command;

fn heatflex(args: &[&str]) -> serde_json::Value {
    let out = Command::new(env!("CARGO_BIN_EXE_heatflex"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap_or(serde_json::Value::Null)
}

#[test]
fn a_week_evaluation_matches_simulate() {
    let policies = common::shipped_policies();
    let p = policies.to_str().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("eval");
    let week = ["--start", "2024-01-08", "--end", "2024-01-15"];
    let mut args = vec![
        "evaluate",
        "--policies",
        p,
        "--controllers",
        "rbc,economy-flex",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend(week);
    heatflex(&args);
    let results: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    let by_name = |n: &str| {
        results["policies"]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["policy"] == n)
            .unwrap()
            .clone()
    };
    let mut sim = vec!["simulate", "--policies", p, "--json", "--controller", "rbc"];
    sim.extend(week);
    assert_eq!(by_name("rbc")["kpis"], heatflex(&sim)["kpis"]);
    let mut sim = vec![
        "simulate",
        "--policies",
        p,
        "--json",
        "--controller",
        "economy-flex",
        "--flex-schedule",
        "study",
    ];
    sim.extend(week);
    let report = heatflex(&sim);
    let flex = by_name("economy-flex");
    assert_eq!(flex["kpis_with_requests"], report["kpis"]);
    assert_eq!(flex["kpis"], report["baseline_kpis"]);
    assert_eq!(flex["days"].as_array().unwrap().len(), 7);
    assert_eq!(flex["regressions"]["cost_sek"]["n"], 7);
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("| avg_setpoint_deviation_k | K |"), "{md}");
    let csv = std::fs::read_to_string(out.join("kpis.csv")).unwrap();
    assert!(
        csv.starts_with("kpi,unit,rbc,economy-flex,economy-flex (requests)\n"),
        "{csv}"
    );
    let days = std::fs::read_to_string(out.join("days.csv")).unwrap();
    assert_eq!(days.lines().count(), 8);

    // The pictures decode, and show the series they should.
    // The day picture's legends sit in their strip right of the charts, never over the data.
    let day = std::fs::read_to_string(out.join("day.svg")).unwrap();
    let strip = (1200 - heatflex::plots::LEGEND_STRIP_PX) as f64;
    for label in ["D-prognosis", "demand with requests", "with requests"] {
        let at = day
            .find(&format!(">\n{label}\n</text>"))
            .unwrap_or_else(|| panic!("no legend entry {label}"));
        let text_start = day[..at].rfind("<text").unwrap();
        let x: f64 = day[text_start..at]
            .split("x=\"")
            .nth(1)
            .and_then(|v| v.split('"').next())
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("no x of {label}: {}", &day[text_start..at]));
        assert!(
            x > strip,
            "{label} at x = {x}, inside the chart (< {strip})"
        );
    }
    for plot in ["regression", "day", "indoor-distribution"] {
        let svg = std::fs::read_to_string(out.join(format!("{plot}.svg"))).unwrap();
        assert!(
            svg.contains("<svg") && svg.trim_end().ends_with("</svg>"),
            "{plot}.svg"
        );
        let decoder = png::Decoder::new(std::io::BufReader::new(
            std::fs::File::open(out.join(format!("{plot}.png"))).unwrap(),
        ));
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (1200, 800), "{plot}.png");
        assert!(buf.iter().any(|b| *b < 100), "{plot}.png is not blank");
    }
    // A text element's content stands on its own line in plotters' SVG.
    let labels = |file: &str| -> Vec<String> {
        let svg = std::fs::read_to_string(out.join(file)).unwrap();
        svg.lines().map(|l| l.trim().to_owned()).collect()
    };
    let has = |lines: &[String], label: &str| lines.iter().any(|l| l == label);
    let regression = labels("regression.svg");
    assert!(has(&regression, "economy-flex") && has(&regression, "Δ cost (SEK)"));
    assert!(!has(&regression, "rbc"), "the RBC provides no flexibility");
    let distribution = labels("indoor-distribution.svg");
    assert!(has(&distribution, "rbc") && has(&distribution, "economy-flex"));
    let day = std::fs::read_to_string(out.join("day.svg")).unwrap();
    for series in [
        "D-prognosis",
        "demand with requests",
        "allowed band",
        "indoor temperature",
    ] {
        assert!(day.contains(series), "day.svg shows {series}");
    }
}

/// `heatflex report guard` on the shipped policies over four January days (each MPC row plans
/// three runs, so the days are few; the season's table is docs/results.md): one row per
/// controller that answers requests (the RBC, each flexibility policy, both MPCs); inside the
/// guard the RBC and each policy answer more of the study's requested hours inside their bounds
/// than alone, and the MPC alone more than any of them alone; the household's view of the
/// guarded answers follows, side by side.
#[test]
fn the_guard_report_answers_more_requested_hours_than_the_policies_alone() {
    let out = Command::new(env!("CARGO_BIN_EXE_heatflex"))
        .args([
            "report",
            "guard",
            "--start",
            "2024-01-08",
            "--end",
            "2024-01-12",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let (guard, household) = text
        .split_once("The guarded answers side by side")
        .expect("two tables");
    fn rows(table: &str) -> Vec<Vec<String>> {
        table
            .lines()
            .filter(|l| {
                l.starts_with("| ")
                    && (l.contains("-flex") || l.starts_with("| rbc") || l.starts_with("| mpc"))
            })
            .map(|l| l.split('|').map(|c| c.trim().to_owned()).collect())
            .collect()
    }
    let guard_rows = rows(guard);
    assert_eq!(guard_rows.len(), 6, "{text}");
    assert_eq!(guard_rows[0][1], "rbc");
    let percent = |cell: &str| cell.trim_end_matches(" %").parse::<f64>().unwrap();
    let (planned, others): (Vec<_>, Vec<_>) =
        guard_rows.iter().partition(|row| row[1].starts_with("mpc"));
    assert_eq!(planned.len(), 2, "{text}");
    for row in &others {
        let (alone, guarded) = (percent(&row[2]), percent(&row[3]));
        assert!(
            guarded > alone,
            "{}: {guarded} % against {alone} % alone",
            row[1]
        );
    }
    // The MPC plans the request's bounds in: alone it answers more than any other alone, and the
    // guard takes nothing from it.
    let best_other = others.iter().map(|r| percent(&r[2])).fold(0.0, f64::max);
    for row in &planned {
        let (alone, guarded) = (percent(&row[2]), percent(&row[3]));
        assert!(alone > best_other && guarded >= alone, "{row:?}: {text}");
    }
    let household_rows = rows(household);
    assert_eq!(household_rows.len(), 6, "{text}");
    for row in household_rows {
        // Response rate, activated kWh, Δcost, rebound peaks: numbers.
        assert!(percent(&row[2]) > 0.0, "{row:?}");
        row[4].parse::<f64>().unwrap();
        let (median, max) = row[7].split_once(" / ").unwrap();
        assert!(median.parse::<f64>().unwrap() <= max.parse::<f64>().unwrap());
    }
}

/// `--buildings`: each house's KPIs are what `simulate --building` gives for it, a bad entry is
/// refused with its position and name, and nothing is written then.
#[test]
fn a_portfolio_evaluation_matches_simulate_per_building() {
    let policies = common::shipped_policies();
    let p = policies.to_str().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let list = dir.path().join("buildings.json");
    std::fs::write(
        &list,
        r#"[{"name": "small tank", "tank_volume_m3": 0.3},
            {"name": "from the API", "parameters": {"transmission_w_per_k": 140}},
            {}]"#,
    )
    .unwrap();
    let out = dir.path().join("portfolio");
    let week = ["--start", "2024-01-08", "--end", "2024-01-15"];
    let mut args = vec![
        "evaluate",
        "--policies",
        p,
        "--controllers",
        "rbc,comfort-flex",
        "--buildings",
        list.to_str().unwrap(),
        "--threads",
        "2",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend(week);
    heatflex(&args);
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("portfolio.json")).unwrap())
            .unwrap();
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 6);
    let houses = [
        ("small tank", r#"{"tank_volume_m3": 0.3}"#),
        ("from the API", r#"{"transmission_w_per_k": 140}"#),
        ("building-3", "{}"),
    ];
    for (i, (name, params)) in houses.iter().enumerate() {
        let file = dir.path().join(format!("house{i}.json"));
        std::fs::write(&file, params).unwrap();
        for (j, controller) in ["rbc", "comfort-flex"].iter().enumerate() {
            let row = &rows[i * 2 + j];
            assert_eq!(row["building"], *name);
            assert_eq!(row["controller"], *controller);
            let mut sim = vec![
                "simulate",
                "--policies",
                p,
                "--json",
                "--controller",
                controller,
                "--building",
                file.to_str().unwrap(),
            ];
            sim.extend(week);
            assert_eq!(
                row["kpis"],
                heatflex(&sim)["kpis"],
                "{name} under {controller}"
            );
        }
    }
    let csv = std::fs::read_to_string(out.join("portfolio.csv")).unwrap();
    assert_eq!(csv.lines().count(), 7);

    std::fs::write(
        &list,
        r#"[{"name": "ok"}, {"name": "bad", "tank_volume_m3": -1}]"#,
    )
    .unwrap();
    let bad_out = dir.path().join("bad");
    let refused = Command::new(env!("CARGO_BIN_EXE_heatflex"))
        .args([
            "evaluate",
            "--policies",
            p,
            "--buildings",
            list.to_str().unwrap(),
        ])
        .args(["--out", bad_out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!refused.status.success());
    let reason = String::from_utf8_lossy(&refused.stderr);
    assert!(
        reason.contains("building 2") && reason.contains("tank_volume_m3"),
        "{reason}"
    );
    assert!(!bad_out.exists(), "nothing written");
}
