-- A request's offer is stored once, in flex_offers, and read back with the request by its id.
CREATE INDEX flex_offers_by_request ON flex_offers (flex_request_id);
