-- Settlement: a DSO's settlement contract (JSON: price mode, threshold, fee, penalty, time zone,
-- meter boundary; none: the defaults), each order's local day for the monthly statement, and the
-- guarantee that a D-prognosis is never revised in place (an order's baseline is the one it
-- refers to, as it was when the order was made).
ALTER TABLE participants ADD COLUMN settlement_contract TEXT;

ALTER TABLE flex_orders ADD COLUMN period TEXT;
UPDATE flex_orders SET period = (
    SELECT json_extract(o.body, '$.period') FROM flex_offers o WHERE o.id = flex_orders.flex_offer_id
);
CREATE INDEX flex_orders_by_period ON flex_orders (owner, period);

CREATE TRIGGER d_prognoses_are_never_revised_in_place BEFORE UPDATE ON d_prognoses
BEGIN
    SELECT RAISE(ABORT, 'a D-prognosis is never revised in place: a revision is a new D-prognosis');
END;
