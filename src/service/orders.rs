//! Ordering one option of an offer (JSON API and UFTP FlexOrder alike).

use super::{ServiceError, ServiceResult, Services, new_id, now_text};
use crate::domain::records::FlexOrder;
use crate::domain::{Owner, RejectionReason};
use crate::store::OrderInserted;

/// An order for one option of an offer.
#[derive(Debug, Clone)]
pub struct NewOrder {
    pub flex_offer_id: String,
    pub option_reference: String,
    pub order_reference: String,
    /// Share of the option ordered, at least its `min_activation_factor` (default 1).
    pub activation_factor: Option<f64>,
}

/// How an order was taken.
#[derive(Debug)]
pub enum Ordered {
    /// Stored now.
    New(FlexOrder),
    /// The same order (option, reference and factor) the offer already has, sent again: a retry
    /// over HTTP, or a UFTP FlexOrder processed again after a crash.
    Replay(FlexOrder),
}

impl Ordered {
    pub fn order(self) -> FlexOrder {
        match self {
            Ordered::New(o) | Ordered::Replay(o) => o,
        }
    }
}

impl Services {
    /// Orders one option of an offer and stores the order; an offer is ordered at most once, and
    /// the same order sent again is answered with the stored one.
    pub async fn place_order(&self, owner: &Owner, body: NewOrder) -> ServiceResult<Ordered> {
        let offer = self
            .db
            .offer(owner, &body.flex_offer_id)
            .await?
            .ok_or_else(|| {
                ServiceError::not_found("FlexOffer", &body.flex_offer_id, Some("flex_offer_id"))
                    .reason(RejectionReason::UnknownReference)
            })?;
        if body.order_reference.trim().is_empty() {
            return Err(ServiceError::invalid(
                "order_reference",
                "`order_reference` must not be empty",
            ));
        }
        let option = offer
            .options
            .iter()
            .find(|o| o.option_reference == body.option_reference)
            .ok_or_else(|| {
                ServiceError::invalid(
                    "option_reference",
                    format!(
                        "offer {} has no option `{}`",
                        offer.id, body.option_reference
                    ),
                )
                .reason(RejectionReason::UnknownReference)
            })?;
        let factor = body.activation_factor.unwrap_or(1.0);
        if !(option.min_activation_factor..=1.0).contains(&factor) {
            return Err(ServiceError::invalid(
                "activation_factor",
                format!(
                    "activation_factor {factor} must be in {}..1",
                    option.min_activation_factor
                ),
            ));
        }
        if self.settings.clock.now().fixed_offset() > offer.expiration_date_time {
            return Err(ServiceError::conflict(
                Some("flex_offer_id"),
                format!(
                    "offer {} expired at {} (Reference Message Expired)",
                    offer.id,
                    offer.expiration_date_time.to_rfc3339()
                ),
            )
            .reason(RejectionReason::ReferenceMessageExpired));
        }
        let order = FlexOrder {
            id: new_id(),
            flex_offer_id: offer.id.clone(),
            option_reference: option.option_reference.clone(),
            order_reference: body.order_reference.clone(),
            policy: option.policy.clone(),
            activation_factor: factor,
            price: option.price_for(factor),
            currency: offer.currency.clone(),
            isps: option.isps_for(factor),
            created_at: now_text(),
        };
        match self
            .db
            .insert_order(owner, &order, offer.period, &option.dispatch)
            .await?
        {
            OrderInserted::New => Ok(Ordered::New(order)),
            OrderInserted::Taken(taken)
                if taken.option_reference == order.option_reference
                    && taken.order_reference == order.order_reference
                    && taken.activation_factor == order.activation_factor =>
            {
                Ok(Ordered::Replay(*taken))
            }
            OrderInserted::Taken(_) => Err(ServiceError::conflict(
                Some("flex_offer_id"),
                format!("offer {} was already ordered (Already Submitted)", offer.id),
            )
            .reason(RejectionReason::AlreadySubmitted)),
        }
    }

    /// A stored order.
    pub async fn order(&self, owner: &Owner, id: &str) -> ServiceResult<FlexOrder> {
        self.db
            .order(owner, id)
            .await?
            .ok_or_else(|| ServiceError::not_found("FlexOrder", id, None))
    }
}
