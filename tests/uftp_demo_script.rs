//! `scripts/uftp-demo.sh` end to end: its own heatflex and the shapeshifter-uftp DSO on loopback,
//! FlexRequest → FlexOffer → FlexOrder, the offer read back through the JSON API.

mod common;

use std::process::Command;

#[test]
fn uftp_demo_script_end_to_end() {
    let out = Command::new(common::root().join("scripts/uftp-demo.sh"))
        .env("HEATFLEX_BIN", env!("CARGO_BIN_EXE_heatflex"))
        .env("HEATFLEX_POLICIES", common::shipped_policies())
        // A winter day of the reference year, "tomorrow" on the service's clock.
        .env("PERIOD", "2024-01-15")
        .env("HEATFLEX_CLOCK_START", common::TEST_NOW)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("FlexRequestResponse: Accepted"), "{stdout}");
    assert!(stdout.contains("FlexOrderResponse: Accepted"), "{stdout}");
    assert!(stdout.contains("option-1 (comfort-flex)"), "{stdout}");
    for line in [
        "out D-Prognosis          delivered Accepted",
        "out FlexOffer            delivered Accepted",
        "in FlexOrder            processed Accepted",
    ] {
        assert!(stdout.contains(line), "{line} missing from\n{stdout}");
    }
}
