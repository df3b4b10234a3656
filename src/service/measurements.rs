//! Measurements of the real houses, and the one a twin's day starts from.

use super::{ServiceError, ServiceResult, Services, new_id, now_text};
use crate::domain::measurement::Measurement;
pub use crate::domain::measurement::Reading as NewMeasurement;
use crate::domain::records::Building;
use crate::domain::{IspDay, Owner};

impl Services {
    /// Records a measurement (a state sample) of one of the owner's buildings; one of the same
    /// instant is replaced, keeping its id. The sample as stored, and whether it is new.
    pub async fn record_measurement(
        &self,
        owner: &Owner,
        building_id: &str,
        body: NewMeasurement,
    ) -> ServiceResult<(Measurement, bool)> {
        let building = self.building(owner, building_id, None).await?;
        let m = Measurement::new(
            new_id(),
            building.id,
            body,
            self.settings.clock.now(),
            now_text(),
        )
        .map_err(|e| ServiceError::invalid(e.field, e.detail))?;
        let (id, new) = self.db.upsert_measurement(owner, &m).await?;
        Ok((Measurement { id, ..m }, new))
    }

    /// The measurement each of `buildings`' twins of `day` starts from (the latest before the
    /// day, if not older than the configured age), and a sentence saying what the twin started
    /// from; read in one query for all of them.
    pub(super) async fn start_measurements(
        &self,
        owner: &Owner,
        buildings: &[&Building],
        day: &IspDay,
    ) -> ServiceResult<Vec<(Option<Measurement>, String)>> {
        let day_start = day.instant_of(day.start_s);
        let ids: Vec<&str> = buildings.iter().map(|b| b.id.as_str()).collect();
        let mut latest = self.db.latest_measurements(owner, &ids, day_start).await?;
        Ok(buildings
            .iter()
            .map(|b| self.start_from(latest.remove(&b.id), day_start))
            .collect())
    }

    fn start_from(
        &self,
        latest: Option<Measurement>,
        day_start: chrono::DateTime<chrono::Utc>,
    ) -> (Option<Measurement>, String) {
        let settings = self.settings.twin;
        let warm_up = format!("a simulated warm-up of {} days", settings.warmup_days);
        match latest {
            None => (None, format!("{warm_up} (no measurement before the day)")),
            Some(m)
                if (day_start - m.measured_at).num_seconds() > settings.measurement_max_age_s =>
            {
                let note = format!(
                    "{warm_up} (the latest measurement, {}, is older than {} h and was ignored)",
                    m.measured_at.to_rfc3339(),
                    settings.measurement_max_age_s / 3600
                );
                (None, note)
            }
            Some(m) => {
                let note = format!(
                    "measured {}: indoor {:.2} °C, tank {:.2} °C, simulated on to the day's start",
                    m.measured_at.to_rfc3339(),
                    m.indoor_c,
                    m.tank_c
                );
                (Some(m), note)
            }
        }
    }
}
