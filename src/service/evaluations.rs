//! Season evaluations: what to evaluate, checked (the jobs that run them are the JSON API's).

use chrono::NaiveDate;

use super::{ServiceError, ServiceResult, Services};
use crate::evaluation::{DailyWindow, EvaluationSpec};

/// An evaluation to run.
#[derive(Debug, Clone)]
pub struct NewEvaluation {
    pub building_id: String,
    /// Controllers to evaluate (default: every installed one).
    pub policies: Option<Vec<String>>,
    pub start: Option<NaiveDate>,
    pub end: Option<NaiveDate>,
    /// Only the study's PTU (PT60M) is supported.
    pub isp_duration: Option<String>,
    /// The daily congestion window (default: the study's).
    pub window: Option<DailyWindow>,
}

impl Services {
    /// The evaluation a request describes, with the building's house, or the field at fault.
    pub async fn evaluation_spec(&self, body: NewEvaluation) -> ServiceResult<EvaluationSpec> {
        let params = self
            .building(&body.building_id, Some("building_id"))
            .await?
            .house()
            .map_err(ServiceError::internal)?;
        let available = self.controllers.available();
        let policies = body.policies.unwrap_or_else(|| available.clone());
        if policies.is_empty() {
            return Err(ServiceError::invalid(
                "policies",
                "give at least one controller",
            ));
        }
        for (i, p) in policies.iter().enumerate() {
            if !available.contains(p) {
                return Err(ServiceError::invalid(
                    format!("policies[{i}]"),
                    format!("unknown policy `{p}` (available: {})", available.join(", ")),
                ));
            }
        }
        let start = body
            .start
            .unwrap_or(NaiveDate::from_ymd_opt(2024, 1, 1).expect("date"));
        let end = body
            .end
            .unwrap_or(NaiveDate::from_ymd_opt(2024, 4, 1).expect("date"));
        if end <= start {
            return Err(ServiceError::invalid(
                "end",
                format!("the period {start} .. {end} is empty (end exclusive)"),
            ));
        }
        heatflex_env::Period::from_dates(start, end)
            .map_err(|e| ServiceError::invalid("start", e.to_string()))?;
        match body.isp_duration.as_deref() {
            None | Some("PT60M") | Some("PT1H") => {}
            Some(other) => {
                return Err(ServiceError::invalid(
                    "isp_duration",
                    format!("`{other}` is not supported for evaluations (PT60M, the study's PTU)"),
                ));
            }
        }
        let window = match body.window {
            None => DailyWindow::STUDY,
            Some(w) => {
                if w.start_hour >= 24 || w.end_hour > 24 || w.start_hour >= w.end_hour {
                    return Err(ServiceError::invalid(
                        "schedule.start_hour",
                        format!(
                            "the window {}:00–{}:00 does not lie inside a day",
                            w.start_hour, w.end_hour
                        ),
                    ));
                }
                if !(w.min_kwh_per_h.is_finite() && w.max_kwh_per_h.is_finite())
                    || w.min_kwh_per_h < 0.0
                    || w.min_kwh_per_h > w.max_kwh_per_h
                {
                    return Err(ServiceError::invalid(
                        "schedule.min_kwh_per_h",
                        "the allowed demand needs 0 ≤ min_kwh_per_h ≤ max_kwh_per_h",
                    ));
                }
                w
            }
        };
        Ok(EvaluationSpec {
            policies,
            start,
            end,
            window,
            params,
        })
    }
}
