//! Registering and reading buildings.

use std::collections::BTreeMap;

use heatflex_house::HouseParams;

use super::{ServiceError, ServiceResult, Services, new_id, now_text};
use crate::domain::records::Building;
use crate::domain::{EntityAddress, Owner, signals, time};

/// The time zone of a building registered without one.
pub const DEFAULT_TIME_ZONE: &str = "Europe/Stockholm";

/// A building to register.
#[derive(Debug, Clone)]
pub struct NewBuilding {
    pub name: String,
    pub congestion_point: String,
    pub time_zone: Option<String>,
    /// `SE1`..`SE4` (default `SE3`).
    pub bidding_zone: Option<String>,
    /// Overrides of house parameters by name, checked against their physical ranges.
    pub parameters: BTreeMap<String, f64>,
}

impl Services {
    /// Registers a building: its name, congestion point, time zone and house parameters.
    pub async fn register_building(
        &self,
        owner: &Owner,
        body: NewBuilding,
    ) -> ServiceResult<Building> {
        if body.name.trim().is_empty() || body.name.len() > 200 {
            return Err(ServiceError::invalid(
                "name",
                "`name` must be 1..200 characters",
            ));
        }
        let congestion_point: EntityAddress =
            body.congestion_point
                .parse()
                .map_err(|e: crate::domain::ParseError| {
                    ServiceError::invalid("congestion_point", e.to_string())
                })?;
        let time_zone = body
            .time_zone
            .clone()
            .unwrap_or_else(|| DEFAULT_TIME_ZONE.into());
        if time::parse_time_zone(&time_zone).is_none() {
            return Err(ServiceError::invalid(
                "time_zone",
                format!("time zone `{time_zone}` is not supported"),
            ));
        }
        let bidding_zone = body
            .bidding_zone
            .clone()
            .unwrap_or_else(|| signals::DEFAULT_BIDDING_ZONE.into());
        signals::check_zone(&bidding_zone)
            .map_err(|e| ServiceError::invalid("bidding_zone", e.detail))?;
        let mut params = HouseParams::default();
        for (name, value) in &body.parameters {
            params
                .set(name, *value)
                .map_err(|e| ServiceError::invalid(format!("parameters.{name}"), e.to_string()))?;
        }
        params.validate().map_err(|e| {
            ServiceError::invalid(format!("parameters.{}", e.field()), e.to_string())
        })?;
        let building = Building {
            id: new_id(),
            name: body.name.trim().to_owned(),
            congestion_point: congestion_point.to_string(),
            time_zone,
            bidding_zone,
            parameters: HouseParams::NAMES
                .iter()
                .map(|n| (n.to_string(), params.get(n).unwrap_or_default()))
                .collect(),
            overrides: body.parameters,
            created_at: now_text(),
        };
        self.db.insert_building(owner, &building).await?;
        Ok(building)
    }

    /// A building by id; `field` names the request field that referred to it, if any.
    pub async fn building(
        &self,
        owner: &Owner,
        id: &str,
        field: Option<&str>,
    ) -> ServiceResult<Building> {
        self.db
            .building(owner, id)
            .await?
            .ok_or_else(|| ServiceError::not_found("building", id, field))
    }

    /// A page of buildings in registration order, and how many there are.
    pub async fn buildings(
        &self,
        owner: &Owner,
        limit: Option<i64>,
        offset: Option<i64>,
    ) -> ServiceResult<(Vec<Building>, i64, i64, i64)> {
        let (limit, offset) = super::page(limit, offset, 20, 100)?;
        let (items, total) = self.db.buildings(owner, limit, offset).await?;
        Ok((items, total, limit, offset))
    }
}
