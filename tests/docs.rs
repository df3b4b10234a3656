//! The documentation names every model parameter and KPI the code has.

use heatflex_env::{KpiAccumulator, KpiSettings};
use heatflex_house::HouseParams;

fn keys_of(value: serde_json::Value) -> Vec<String> {
    value.as_object().unwrap().keys().cloned().collect()
}

fn doc(name: &str) -> String {
    std::fs::read_to_string(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(name)).unwrap()
}

#[test]
fn model_doc_lists_every_parameter() {
    let text = doc("docs/model.md");
    let keys = keys_of(serde_json::to_value(HouseParams::default()).unwrap());
    assert!(keys.len() > 40);
    for key in keys {
        assert!(
            text.contains(&format!("| `{key}` |")),
            "docs/model.md has no table row for `{key}`"
        );
    }
}

#[test]
fn kpi_doc_lists_every_kpi() {
    let text = doc("docs/kpis.md");
    let kpis = KpiAccumulator::new(KpiSettings::default(), 0).finish();
    for key in keys_of(serde_json::to_value(kpis).unwrap()) {
        assert!(
            text.contains(&format!("`{key}`")),
            "docs/kpis.md does not define `{key}`"
        );
    }
}
