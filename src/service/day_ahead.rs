//! The day-ahead run as use cases: which congestion points are due (each DSO's, once its local
//! time passes `--day-ahead-at`), a point's DSO, and a due point's D-prognoses. Sending them is
//! the UFTP face's part (`crate::uftp::day_ahead`).

use std::collections::HashMap;

use chrono::{NaiveDate, NaiveTime};

use super::{ServiceResult, Services};
use crate::domain::day_ahead::{DayAheadDue, DayAheadKey, DayAheadShard};
use crate::domain::records::DPrognosis;
use crate::domain::uftp_log::Participant;
use crate::domain::{Role, time};

/// What a due point's D-prognoses came to.
#[derive(Debug)]
pub enum DayAheadMade {
    /// The point's summed D-prognosis (its buildings' are stored with it).
    Made(Box<DPrognosis>),
    /// Nothing to make, and why.
    Nothing(String),
}

impl Services {
    /// The DSO of every congestion point bound to one: the DSO participant the installation
    /// operator bound it to; of several bound to it, the one that sent the latest FlexRequest
    /// for it. A point bound to several of which none has sent a request has no DSO (it is
    /// left out, with a warning, rather than sent to DSOs that may not operate it).
    pub async fn point_dsos(&self) -> ServiceResult<HashMap<String, Participant>> {
        let mut bound: HashMap<String, Vec<Participant>> = HashMap::new();
        for p in self.db.participants().await? {
            if p.role != Role::Dso.as_str() {
                continue;
            }
            for point in &p.congestion_points {
                bound.entry(point.clone()).or_default().push(p.clone());
            }
        }
        let mut dsos = HashMap::with_capacity(bound.len());
        for (point, mut candidates) in bound {
            if candidates.len() == 1 {
                dsos.insert(point, candidates.remove(0));
                continue;
            }
            let domains: Vec<String> = candidates.iter().map(|c| c.domain.clone()).collect();
            match self.db.latest_flex_requester(&point, &domains).await? {
                Some(latest) => {
                    if let Some(dso) = candidates.into_iter().find(|c| c.domain == latest) {
                        dsos.insert(point, dso);
                    }
                }
                None => tracing::warn!(
                    congestion_point = %point,
                    dsos = ?domains,
                    "the point is bound to several DSOs and none has sent a FlexRequest for it: it has no DSO"
                ),
            }
        }
        Ok(dsos)
    }

    /// The points due for their day-ahead D-Prognosis now: every point with a DSO whose local
    /// time (in its market's time zone) is `at` or later, for the DSO's next local day.
    pub async fn day_ahead_due(&self, at: NaiveTime) -> ServiceResult<Vec<DayAheadDue>> {
        let now = self.settings.clock.now();
        let mut due: Vec<DayAheadDue> = self
            .point_dsos()
            .await?
            .into_iter()
            .filter_map(|(point, dso)| {
                let tz = time::parse_time_zone(&dso.time_zone)?;
                let local = now.with_timezone(&tz);
                (local.time() >= at).then(|| DayAheadDue {
                    key: DayAheadKey {
                        dso_domain: dso.domain.clone(),
                        congestion_point: point,
                        period: local.date_naive() + chrono::Duration::days(1),
                    },
                    time_zone: dso.time_zone.clone(),
                    isp_duration: dso.isp_duration.clone(),
                })
            })
            .collect();
        due.sort_by(|a, b| {
            (&a.key.dso_domain, &a.key.congestion_point)
                .cmp(&(&b.key.dso_domain, &b.key.congestion_point))
        });
        Ok(due)
    }

    /// Makes a due point's D-prognoses: one per building of the account the point is assigned
    /// to, each with its policy, and their sum, stored together (as
    /// `POST /v1/congestion-points/{entity_address}/d-prognoses` makes them).
    pub async fn day_ahead_prognoses(&self, due: &DayAheadDue) -> ServiceResult<DayAheadMade> {
        let point = &due.key.congestion_point;
        let Some((owner, _)) = self.db.building_on_congestion_point(point).await? else {
            return Ok(DayAheadMade::Nothing(format!(
                "no building is registered on {point}"
            )));
        };
        let (sum, _) = self
            .point_prognoses(
                &owner,
                point,
                due.key.period,
                &due.isp_duration,
                Some(&due.time_zone),
            )
            .await?;
        Ok(DayAheadMade::Made(Box::new(sum)))
    }

    /// The day-ahead shards of local day `period`, or the latest.
    pub async fn day_ahead_shards(
        &self,
        period: Option<NaiveDate>,
    ) -> ServiceResult<Vec<DayAheadShard>> {
        Ok(self.db.day_ahead_shards(period).await?)
    }
}
