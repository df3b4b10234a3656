//! The parameter sets each building has had, numbered, with the one in use on the building.

use sqlx::Row;

use super::{
    ParameterVersion, ParameterVersions, ParametersApplied, Store, StoreResult, decode, encode, now,
};
use crate::domain::owner::Owner;

#[async_trait::async_trait]
impl ParameterVersions for Store {
    async fn apply_parameters(
        &self,
        owner: &Owner,
        building_id: &str,
        parameters: &std::collections::BTreeMap<String, f64>,
        source: &str,
    ) -> StoreResult<ParametersApplied> {
        let mut tx = self
            .exclusive_tx(&format!("building {building_id}"))
            .await?;
        let current: Option<(String, String)> = sqlx::query_as(
            "SELECT parameters, created_at FROM buildings WHERE id = $1 AND owner = $2",
        )
        .bind(building_id)
        .bind(owner.as_str())
        .fetch_optional(&mut *tx)
        .await?;
        let Some((current, registered_at)) = current else {
            return Ok(ParametersApplied::NoBuilding);
        };
        let existing: Option<i64> = sqlx::query_scalar(
            "SELECT version FROM building_parameter_versions WHERE building_id = $1 AND source = $2",
        )
        .bind(building_id)
        .bind(source)
        .fetch_optional(&mut *tx)
        .await?;
        if let Some(version) = existing {
            return Ok(ParametersApplied::AlreadyApplied(version));
        }
        let last: Option<i64> = sqlx::query_scalar(
            "SELECT MAX(version) FROM building_parameter_versions WHERE building_id = $1",
        )
        .bind(building_id)
        .fetch_one(&mut *tx)
        .await?;
        let insert = "INSERT INTO building_parameter_versions (owner, building_id, version, parameters, source, created_at)
                      VALUES ($1, $2, $3, $4, $5, $6)";
        let previous = match last {
            Some(v) => v,
            None => {
                sqlx::query(insert)
                    .bind(owner.as_str())
                    .bind(building_id)
                    .bind(1i64)
                    .bind(&current)
                    .bind("registration")
                    .bind(&registered_at)
                    .execute(&mut *tx)
                    .await?;
                1
            }
        };
        let version = previous + 1;
        let text = encode(parameters)?;
        sqlx::query(insert)
            .bind(owner.as_str())
            .bind(building_id)
            .bind(version)
            .bind(&text)
            .bind(source)
            .bind(now())
            .execute(&mut *tx)
            .await?;
        sqlx::query("UPDATE buildings SET parameters = $1 WHERE id = $2 AND owner = $3")
            .bind(&text)
            .bind(building_id)
            .bind(owner.as_str())
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(ParametersApplied::Applied { version, previous })
    }

    async fn parameter_versions(
        &self,
        owner: &Owner,
        building_id: &str,
    ) -> StoreResult<Vec<ParameterVersion>> {
        sqlx::query(
            "SELECT version, parameters, source, created_at FROM building_parameter_versions
             WHERE owner = $1 AND building_id = $2 ORDER BY version",
        )
        .bind(owner.as_str())
        .bind(building_id)
        .fetch_all(&self.pool)
        .await?
        .iter()
        .map(|r| {
            Ok(ParameterVersion {
                version: r.try_get("version")?,
                parameters: decode(r.try_get("parameters")?)?,
                source: r.try_get("source")?,
                created_at: r.try_get("created_at")?,
            })
        })
        .collect()
    }
}
