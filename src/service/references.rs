//! The D-prognosis a FlexRequest's deviations refer to. It is the one the DSO holds: the one the
//! request names, else the building's latest for that day (generated or submitted), else one
//! generated now with the building's policy. It is never recomputed behind the DSO's back: a new
//! measurement or signal makes a new revision only when the aggregator asks for one. On a
//! congestion point with several buildings the reference is their sum, a D-prognosis of its own
//! that lists its parts.

use super::prognoses::{NewPrognosis, Origin, day_of};
use super::{ServiceError, ServiceResult, Services, new_id, now_text};
use crate::domain::records::{Building, DPrognosis, FlexRequest, Isp, PrognosisSource};
use crate::domain::{IspDay, Owner};

/// The D-prognoses one FlexRequest is answered against.
pub(super) struct References {
    /// Each answering building with the D-prognosis its deviations refer to.
    pub parts: Vec<(Building, DPrognosis)>,
    /// The D-prognosis the offer names: the one building's, or the congestion point's sum.
    pub reference: DPrognosis,
    /// D-prognoses made for this request, to be stored with it.
    pub new: Vec<DPrognosis>,
}

/// Whether a stored D-prognosis covers the same instants as `day`.
fn same_day(p: &DPrognosis, day: IspDay) -> bool {
    day_of(p.period, &p.isp_duration, &p.time_zone, "d_prognosis_id").is_ok_and(|d| {
        (d.start_s, d.end_s, d.shift_days, d.isp_s)
            == (day.start_s, day.end_s, day.shift_days, day.isp_s)
    })
}

/// The sum of the buildings' D-prognoses of local day `period` in `time_zone`, per ISP.
pub(super) fn sum_of(
    parts: &[(Building, DPrognosis)],
    (period, isp_duration, time_zone): (chrono::NaiveDate, &str, &str),
) -> DPrognosis {
    let (lead, first) = &parts[0];
    let isps = first
        .isps
        .iter()
        .map(|isp| Isp {
            power: parts
                .iter()
                .map(|(_, p)| {
                    p.isps
                        .iter()
                        .find(|i| i.start == isp.start)
                        .map_or(0, |i| i.power)
                })
                .sum(),
            ..*isp
        })
        .collect();
    let all_generated = parts
        .iter()
        .all(|(_, p)| p.source == PrognosisSource::Generated);
    DPrognosis {
        id: new_id(),
        building_id: lead.id.clone(),
        congestion_point: lead.congestion_point.clone(),
        period,
        isp_duration: isp_duration.to_owned(),
        time_zone: time_zone.to_owned(),
        source: if all_generated {
            PrognosisSource::Generated
        } else {
            PrognosisSource::Aggregator
        },
        policy: None,
        isps,
        signals: None,
        twin_start: None,
        parts: parts.iter().map(|(_, p)| p.id.clone()).collect(),
        created_at: now_text(),
    }
}

impl Services {
    /// The references of a FlexRequest answered by `buildings` (see the module doc).
    pub(super) async fn references(
        &self,
        owner: &Owner,
        body: &FlexRequest,
        buildings: Vec<Building>,
        day: IspDay,
    ) -> ServiceResult<References> {
        if let Some(id) = &body.d_prognosis_id {
            return self.named_reference(owner, id, body, &buildings, day).await;
        }
        let mut parts = Vec::with_capacity(buildings.len());
        let mut new = Vec::new();
        for building in buildings {
            let stored = self
                .db
                .prognoses_for_day(owner, &building.id, body.period, &body.isp_duration)
                .await?
                .into_iter()
                .find(|p| p.parts.is_empty() && same_day(p, day));
            let prognosis = match stored {
                Some(p) => p,
                None => {
                    let p = self.generated_for(owner, &building, body, day).await?;
                    new.push(p.clone());
                    p
                }
            };
            parts.push((building, prognosis));
        }
        if parts.len() == 1 {
            let reference = parts[0].1.clone();
            return Ok(References {
                parts,
                reference,
                new,
            });
        }
        let ids: Vec<String> = parts.iter().map(|(_, p)| p.id.clone()).collect();
        let existing = self
            .db
            .prognoses_for_day(owner, &parts[0].0.id, body.period, &body.isp_duration)
            .await?
            .into_iter()
            .find(|p| p.parts == ids && same_day(p, day));
        let reference = match existing {
            Some(p) => p,
            None => {
                let p = sum_of(&parts, (body.period, &body.isp_duration, &body.time_zone));
                new.push(p.clone());
                p
            }
        };
        Ok(References {
            parts,
            reference,
            new,
        })
    }

    /// The D-prognosis the request names, with the buildings it covers.
    async fn named_reference(
        &self,
        owner: &Owner,
        id: &str,
        body: &FlexRequest,
        buildings: &[Building],
        day: IspDay,
    ) -> ServiceResult<References> {
        let field = Some("d_prognosis_id");
        let named = self.prognosis(owner, id, field).await?;
        if named.period != body.period
            || named.isp_duration != body.isp_duration
            || !same_day(&named, day)
        {
            return Err(ServiceError::invalid(
                "d_prognosis_id",
                "the D-prognosis is for another period, ISP duration or other instants (time zone)",
            ));
        }
        let part_ids = if named.parts.is_empty() {
            vec![named.id.clone()]
        } else {
            named.parts.clone()
        };
        let mut parts = Vec::with_capacity(part_ids.len());
        for part_id in &part_ids {
            let p = if *part_id == named.id {
                named.clone()
            } else {
                self.prognosis(owner, part_id, field).await?
            };
            let Some(building) = buildings.iter().find(|b| b.id == p.building_id) else {
                return Err(ServiceError::invalid(
                    "d_prognosis_id",
                    "the D-prognosis is for a building this request does not address",
                ));
            };
            parts.push((building.clone(), p));
        }
        Ok(References {
            parts,
            reference: named,
            new: Vec::new(),
        })
    }

    /// A D-prognosis generated now with the building's policy, for the request's day.
    async fn generated_for(
        &self,
        owner: &Owner,
        building: &Building,
        body: &FlexRequest,
        day: IspDay,
    ) -> ServiceResult<DPrognosis> {
        let policy = self.policy_of(building)?;
        let (powers, sources, twin_start) = self
            .generate_prognosis(owner, building, day, &policy)
            .await?;
        let day_request = NewPrognosis {
            period: body.period,
            isp_duration: body.isp_duration.clone(),
            policy: None,
            isps: None,
        };
        Ok(self.prognosis_record(
            building,
            &body.time_zone,
            &day_request,
            Origin::Generated {
                policy,
                signals: sources,
                twin_start,
            },
            &powers,
        ))
    }
}
