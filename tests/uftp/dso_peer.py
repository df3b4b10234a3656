"""A DSO built on the `shapeshifter-uftp` package, driven by heatflex's interoperability test.

It runs the package's ShapeshifterDsoService on 127.0.0.1 and takes one JSON command per line on
stdin, answering one JSON line on stdout. It captures the exact bytes of every payload it
receives (by wrapping the package's unseal step) so the test can validate them against the UFTP
3.1.0 XSDs. Like a real DSO it answers D-Prognosis, FlexOffer and Metering with Accepted
responses. On
command it refuses deliveries with 503 for a while, as a DSO down for maintenance would.

    python dso_peer.py --dso-domain D --dso-private-key K --agr-domain A --agr-public-key P
        --agr-url URL --xsd-dir DIR
"""

import argparse
import json
import logging
import os
import shutil
import socket
import sys
import tempfile
import threading
import time
from base64 import b64decode
from datetime import UTC, datetime, timedelta
from decimal import Decimal

import shapeshifter_uftp.transport as transport
from lxml import etree
from nacl.bindings import crypto_sign_open
from shapeshifter_uftp import ShapeshifterDsoService
from shapeshifter_uftp.exceptions import TransportException
from shapeshifter_uftp.uftp import (
    AcceptedRejected,
    AvailableRequested,
    ContractSettlement,
    ContractSettlementISP,
    ContractSettlementPeriod,
    DPrognosisResponse,
    FlexOfferResponse,
    FlexOrder,
    FlexOrderISP,
    FlexOrderSettlement,
    FlexOrderSettlementISP,
    FlexRequest,
    FlexRequestISP,
    FlexSettlement,
    MeteringResponse,
    TestMessage,
)
from xsdata.models.datatype import XmlDate

logging.getLogger("shapeshifter-uftp").setLevel(logging.WARNING)

captured: list[dict] = []
lock = threading.Condition()


def describe(raw: bytes) -> dict:
    root = etree.fromstring(raw)
    out = {"type": root.tag, "attrs": dict(root.attrib), "xml": raw.decode("utf-8")}
    out["isps"] = [dict(i.attrib) for i in root.findall("ISP")]
    out["options"] = [
        {"attrs": dict(o.attrib), "isps": [dict(i.attrib) for i in o.findall("ISP")]}
        for o in root.findall("OfferOption")
    ]
    out["statuses"] = [dict(s.attrib) for s in root.findall("FlexOrderSettlementStatus")]
    out["profiles"] = [
        {"attrs": dict(p.attrib), "isps": [dict(i.attrib) for i in p.findall("ISP")]}
        for p in root.findall("Profile")
    ]
    return out


_unseal = transport.unseal_message

# While set, every delivery is refused with 503 (a DSO that is down for maintenance), so the
# sender's outbox keeps them pending; `refused` counts the refusals.
refusing = threading.Event()
refused = 0


class Unavailable(TransportException):
    """Refused delivery: the package answers a TransportException with its status code."""

    http_status_code = 503


def capturing_unseal(message, public_key):
    """Records the signed bytes exactly as received, then lets the package do its work."""
    global refused
    if refusing.is_set():
        with lock:
            refused += 1
        raise Unavailable()
    try:
        # The package hands over the Body already base64-decoded (xs:base64Binary).
        sealed = message if isinstance(message, bytes) else b64decode(message)
        raw = crypto_sign_open(sealed, b64decode(public_key))
        with lock:
            captured.append(describe(raw))
            lock.notify_all()
    except Exception:  # the package raises the proper transport error itself
        pass
    return _unseal(message, public_key)


transport.unseal_message = capturing_unseal


class Dso(ShapeshifterDsoService):
    def process_d_prognosis(self, m):
        self.agr_client(m.sender_domain).send_d_prognosis_response(
            DPrognosisResponse(
                d_prognosis_message_id=m.message_id,
                conversation_id=m.conversation_id,
                result=AcceptedRejected.ACCEPTED,
            )
        )

    def process_flex_offer(self, m):
        self.agr_client(m.sender_domain).send_flex_offer_response(
            FlexOfferResponse(
                flex_offer_message_id=m.message_id,
                conversation_id=m.conversation_id,
                result=AcceptedRejected.ACCEPTED,
            )
        )

    def process_metering(self, m):
        self.agr_client(m.sender_domain).send_metering_response(
            MeteringResponse(
                metering_message_id=m.message_id,
                conversation_id=m.conversation_id,
                result=AcceptedRejected.ACCEPTED,
            )
        )

    def _ignore(self, m):
        pass

    process_flex_request_response = process_flex_order_response = _ignore
    process_flex_offer_revocation = process_flex_reservation_update_response = _ignore
    process_flex_settlement_response = _ignore
    process_dso_portfolio_query_response = process_dso_portfolio_update_response = _ignore


def load_schema(xsd_dir: str) -> etree.XMLSchema:
    """The 3.1.0 DSO schema, with Metering's EAN as 'E' and 18 digits.

    The 3.1.0 XSD's EANType says 'E' and 16 digits, which no 18-digit metering point id (a GSRN,
    as Swedish metering points are) fits; the spec's fix (PR #196), the shapeshifter-uftp
    package and the Java library (PR #221) take 18. Nothing else of the schema is changed.
    """
    with tempfile.TemporaryDirectory(prefix="uftp-xsd-") as patched:
        for name in os.listdir(xsd_dir):
            shutil.copy(os.path.join(xsd_dir, name), patched)
        metering = os.path.join(patched, "UFTP-metering.xsd")
        with open(metering, encoding="utf-8") as f:
            text = f.read()
        assert "[Ee][0-9]{16}" in text, "the 3.1.0 EANType pattern"
        with open(metering, "w", encoding="utf-8") as f:
            f.write(text.replace("[Ee][0-9]{16}", "[Ee][0-9]{18}"))
        return etree.XMLSchema(etree.parse(os.path.join(patched, "UFTP-dso.xsd")))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(match: dict, timeout: float) -> dict | None:
    """The first captured message whose type and attributes equal `match`."""
    deadline = time.monotonic() + timeout
    with lock:
        while True:
            for c in captured:
                if c["type"] == match.get("type") and all(
                    c["attrs"].get(k) == v for k, v in match.get("attrs", {}).items()
                ):
                    return c
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            lock.wait(left)


# Answers go to the original standard output; everything else written there (uvicorn's access
# log, for one) goes to standard error so it cannot garble the protocol.
protocol = os.fdopen(os.dup(1), "w", buffering=1)
os.dup2(2, 1)
sys.stdout = sys.stderr


def answer(reply: dict) -> None:
    protocol.write(json.dumps(reply) + "\n")
    protocol.flush()


def main() -> int:
    ap = argparse.ArgumentParser()
    for a in ["dso-domain", "dso-private-key", "agr-domain", "agr-public-key", "agr-url", "xsd-dir"]:
        ap.add_argument(f"--{a}", required=True)
    args = ap.parse_args()
    port = free_port()
    urls = {
        (args.agr_domain, "AGR"): args.agr_url,
        (args.dso_domain, "DSO"): f"http://127.0.0.1:{port}/shapeshifter/api/v3/message",
    }
    keys = {(args.agr_domain, "AGR"): args.agr_public_key}
    dso = Dso(
        sender_domain=args.dso_domain,
        signing_key=args.dso_private_key,
        key_lookup_function=lambda d, r: keys.get((d, str(r.value if hasattr(r, "value") else r))),
        endpoint_lookup_function=lambda d, r: urls.get((d, str(r.value if hasattr(r, "value") else r))),
        host="127.0.0.1",
        port=port,
    )
    # run_in_thread waits forever if the port cannot be bound: bound it with a deadline.
    starter = threading.Thread(target=dso.run_in_thread, daemon=True)
    starter.start()
    starter.join(20)
    if starter.is_alive():
        answer({"error": f"the DSO service did not start on port {port}"})
        return 1
    schema = load_schema(args.xsd_dir)
    client = dso.agr_client(args.agr_domain)
    answer({"ready": True, "port": port, "endpoint": urls[(args.dso_domain, "DSO")]})
    last_flex_request = None
    for line in sys.stdin:
        cmd = json.loads(line)
        name = cmd["cmd"]
        try:
            if name == "flex_request":
                now = datetime.now(UTC)
                fr = FlexRequest(
                    isp_duration=cmd.get("isp_duration", "PT15M"),
                    time_zone=cmd["time_zone"],
                    period=XmlDate.from_string(cmd["period"]),
                    congestion_point=cmd["congestion_point"],
                    revision=1,
                    expiration_date_time=(
                        now + timedelta(minutes=cmd.get("expires_in_minutes", 120))
                    ).isoformat(),
                    isps=[
                        FlexRequestISP(
                            disposition=AvailableRequested(i["disposition"]),
                            min_power=i["min_power"],
                            max_power=i["max_power"],
                            start=i["start"],
                            duration=i["duration"],
                        )
                        for i in cmd["isps"]
                    ],
                )
                client.send_flex_request(fr)  # raises unless HTTP 200
                last_flex_request = fr
                reply = {"message_id": fr.message_id, "conversation_id": fr.conversation_id}
            elif name == "route":
                # Where the next messages go (one replica of the AGR or another).
                client.recipient_endpoint = cmd["agr_url"]
                # The replies of the DSO's service (a D-PrognosisResponse) go there too.
                urls[(args.agr_domain, "AGR")] = cmd["agr_url"]
                reply = {"agr_url": client.recipient_endpoint}
            elif name == "resend":
                # The last FlexRequest again, same MessageID, to the current route.
                client.send_flex_request(last_flex_request)
                reply = {"message_id": last_flex_request.message_id}
            elif name == "flex_order":
                offer = cmd["offer"]
                option = offer["options"][cmd.get("option", 0)]
                a = offer["attrs"]
                order = FlexOrder(
                    isp_duration=a["ISP-Duration"],
                    time_zone=a["TimeZone"],
                    period=XmlDate.from_string(a["Period"]),
                    congestion_point=a["CongestionPoint"],
                    flex_offer_message_id=a["MessageID"],
                    d_prognosis_message_id=a.get("D-PrognosisMessageID"),
                    conversation_id=a["ConversationID"],
                    price=option["attrs"]["Price"],
                    currency=a["Currency"],
                    order_reference=cmd.get("order_reference", "order-0001"),
                    option_reference=option["attrs"]["OptionReference"],
                    activation_factor="1.00",
                    isps=[
                        FlexOrderISP(
                            power=int(i["Power"]), start=int(i["Start"]), duration=int(i["Duration"])
                        )
                        for i in option["isps"]
                    ],
                )
                client.send_flex_order(order)
                reply = {"message_id": order.message_id}
            elif name == "flex_settlement":
                # The DSO's own figures per order and ISP. The package (as the 3.1.0 XSD) wants
                # a ContractSettlement too, though no bilateral contract exists: one of zeros.
                period = XmlDate.from_string(cmd["period_start"])
                settlement = FlexSettlement(
                    period_start=period,
                    period_end=XmlDate.from_string(cmd["period_end"]),
                    currency=cmd.get("currency", "SEK"),
                    flex_order_settlements=[
                        FlexOrderSettlement(
                            order_reference=o["order_reference"],
                            period=XmlDate.from_string(o["period"]),
                            congestion_point=o["congestion_point"],
                            d_prognosis_message_id=o.get("d_prognosis_message_id"),
                            price=Decimal(str(o["price"])).quantize(Decimal("0.0001")),
                            penalty=Decimal(str(o["penalty"])).quantize(Decimal("0.0001")),
                            net_settlement=Decimal(str(o["net"])).quantize(Decimal("0.0001")),
                            isps=[
                                FlexOrderSettlementISP(
                                    start=i["start"],
                                    duration=1,
                                    baseline_power=int(i["baseline_w"]),
                                    ordered_flex_power=int(i["ordered_w"]),
                                    actual_power=int(i["actual_w"]),
                                    delivered_flex_power=int(i["delivered_w"]),
                                    power_deficiency=int(i["deficiency_w"]),
                                )
                                for i in o["isps"]
                            ],
                        )
                        for o in cmd["orders"]
                    ],
                    contract_settlements=[
                        ContractSettlement(
                            contract_id="none",
                            periods=[
                                ContractSettlementPeriod(
                                    period=period,
                                    isps=[ContractSettlementISP(start=1, reserved_power=0)],
                                )
                            ],
                        )
                    ],
                )
                client.send_flex_settlement(settlement)
                reply = {"message_id": settlement.message_id}
            elif name == "test_message":
                message = TestMessage()
                client.send_test_message(message)
                reply = {"message_id": message.message_id, "conversation_id": message.conversation_id}
            elif name == "wait":
                found = wait_for(cmd["match"], cmd.get("timeout", 30))
                reply = {"message": found}
            elif name == "refuse":
                if cmd["on"]:
                    refusing.set()
                else:
                    refusing.clear()
                reply = {"refusing": refusing.is_set()}
            elif name == "received":
                # Every accepted arrival, duplicates included, in order.
                with lock:
                    reply = {
                        "refused": refused,
                        "messages": [{"type": c["type"], "attrs": c["attrs"]} for c in captured],
                    }
            elif name == "validate":
                results = []
                with lock:
                    for c in captured:
                        doc = etree.fromstring(c["xml"].encode("utf-8"))
                        ok = schema.validate(doc)
                        results.append(
                            {"type": c["type"], "valid": ok, "errors": [str(e) for e in schema.error_log]}
                        )
                reply = {"results": results}
            elif name == "stop":
                answer({"stopped": True})
                break
            else:
                reply = {"error": f"unknown command {name}"}
        except Exception as e:  # reported to the test, which fails with it
            reply = {"error": f"{type(e).__name__}: {e}"}
        answer(reply)
    dso.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
