"""The OPC UA server against asyncua's own client, during a real-time run (speed-up 20).

Browse, read with units, subscribe, call Start and Accept; refused and changing nothing:
K = -5 and K = 1e9, a write to a read-only variable, an anonymous write, a wrong password
(every refusal with its status and audit line: test_hmi_refusals.py).
"""

from __future__ import annotations

import asyncio
import json
import math
import time

import numpy as np
import pytest

asyncua = pytest.importorskip("asyncua")
from asyncua import Client, ua  # noqa: E402
from asyncua.crypto.cert_gen import setup_self_signed_certificate  # noqa: E402
from cryptography.x509.oid import ExtendedKeyUsageOID  # noqa: E402
from hmi_runtime import PASSWORD, VIEWER_PASSWORD, HmiRun  # noqa: E402

NS = "urn:softplc:hmi"


async def _client_cert(tmp):
    key, cert = tmp / "client_key.pem", tmp / "client_cert.der"
    await setup_self_signed_certificate(key, cert, "urn:test:client", "localhost",
                                        [ExtendedKeyUsageOID.CLIENT_AUTH],
                                        {"commonName": "hmi test client"})
    return key, cert


async def _connect(url, key, cert, user=None, password=None):
    client = Client(url, timeout=10)
    client.application_uri = "urn:test:client"
    if user is not None:
        client.set_user(user)
        client.set_password(password)
    await client.set_security_string(f"Basic256Sha256,SignAndEncrypt,{cert},{key}")
    await client.connect()
    return client


async def _node(client, *path):
    idx = await client.get_namespace_index(NS)
    return await client.nodes.objects.get_child([f"{idx}:{p}" for p in ("SoftPLC", *path)])


@pytest.fixture
def run(tmp_path, monkeypatch):
    monkeypatch.setenv("SOFTPLC_HMI_PASSWORD", PASSWORD)
    monkeypatch.setenv("SOFTPLC_HMI_VIEWER_PASSWORD", VIEWER_PASSWORD)
    with HmiRun(tmp_path, anonymous="read", web=False) as r:
        yield r


def test_opcua_faceplate_browse_read_subscribe_call_and_refusals(run, tmp_path):
    asyncio.run(_scenario(run, tmp_path))


async def _scenario(run, tmp):
    key, cert = await _client_cert(tmp)
    url = run.opcua_url
    assert url.startswith("opc.tcp://127.0.0.1:")

    # the server offers only Basic256Sha256 Sign & Encrypt
    probe = Client(url, timeout=10)
    endpoints = await probe.connect_and_get_server_endpoints()
    assert {e.SecurityPolicyUri.rsplit("#", 1)[-1] for e in endpoints} == {"Basic256Sha256"}
    assert {e.SecurityMode for e in endpoints} == {ua.MessageSecurityMode.SignAndEncrypt}

    # a wrong password is refused
    with pytest.raises(ua.UaError):
        bad = await _connect(url, key, cert, "operator", "not the password")
        await bad.disconnect()

    client = await _connect(url, key, cert, "operator", PASSWORD)
    try:
        loop = await _node(client, "Loops", "lower_tank")
        children = {(await c.read_browse_name()).Name for c in await loop.get_children()}
        assert {"PV", "SP", "CV", "mode", "K", "Ti", "Td", "b", "state", "phase",
                "elapsed_s", "remaining_s", "suggested_K", "suggested_Ms", "Models",
                "Start", "Abort", "Accept", "Reject"} <= children
        image = await _node(client, "Image")
        assert {"level", "pump", "confirm"} <= {
            (await c.read_browse_name()).Name for c in await image.get_children()}

        # read with units: EUInformation with UNECE codes
        pv = await loop.get_child(f"{loop.nodeid.NamespaceIndex}:PV")
        eu = await (await pv.get_child("0:EngineeringUnits")
                    ).read_value()
        assert eu.DisplayName.Text == "m"
        assert eu.UnitId == (ord("M") << 16) | (ord("T") << 8) | ord("R")
        level = await image.get_child(f"{loop.nodeid.NamespaceIndex}:level")
        run.wait(lambda: run.session.y_now > 0.1, 20, "the level in the image")
        await asyncio.sleep(0.5)
        assert abs(await level.read_value() - 0.15) < 0.02
        assert await level.read_data_type_as_variant_type() == ua.VariantType.Double
        idx = loop.nodeid.NamespaceIndex
        k_node = await loop.get_child(f"{idx}:K")
        k_range = await (await k_node.get_child("0:EURange")).read_value()
        assert (k_range.Low, k_range.High) == (0.5, 200.0)

        # subscribe at 100 ms: the task time advances in the notifications
        seen = []

        class Handler:
            def datachange_notification(self, node, val, data):
                seen.append(val)

        sub = await client.create_subscription(100, Handler())
        await sub.subscribe_data_change(await loop.get_child(f"{idx}:t"))
        await asyncio.sleep(2.0)
        assert len(seen) >= 5 and seen[-1] > seen[0]

        # refused writes change nothing
        k_before = run.session.pid.K
        for bad_k in (-5.0, 1e9):
            with pytest.raises(ua.UaStatusCodeError) as err:
                await k_node.write_value(ua.DataValue(ua.Variant(bad_k, ua.VariantType.Double)))
            assert err.value.code == ua.StatusCodes.BadOutOfRange
        with pytest.raises(ua.UaStatusCodeError):  # read-only
            await pv.write_value(ua.DataValue(ua.Variant(0.2, ua.VariantType.Double)))
        with pytest.raises(ua.UaStatusCodeError):  # an input is never on the whitelist
            await level.write_value(ua.DataValue(ua.Variant(0.2, ua.VariantType.Double)))
        await asyncio.sleep(0.5)
        assert run.session.pid.K == k_before
        assert run.driver.counts["accepted"] == 0  # nothing reached the runtime

        # Accept before there is a suggestion: refused by the session, with the reason
        accept = await loop.get_child(f"{idx}:Accept")
        start = await loop.get_child(f"{idx}:Start")
        with pytest.raises(ua.UaStatusCodeError) as err:
            await loop.call_method(accept)
        assert err.value.code == ua.StatusCodes.BadInvalidState

        # Start once the session waits for it; the phase advances
        run.wait(lambda: run.session.plan[0][0] == "WAIT", 60, "the session's WAIT step")
        assert await loop.call_method(start) == ""
        phase = await loop.get_child(f"{idx}:phase")
        run.wait(lambda: run.session.plan[0][0] == "AUTOTUNE", 10, "the experiment")
        phases = set()
        deadline = time.monotonic() + 240
        while run.session.plan[0][0] != "CONFIRM":
            phases.add(await phase.read_value())
            assert time.monotonic() < deadline, f"no suggestion; session at {run.session.plan[0]}"
            await asyncio.sleep(0.3)
        assert {"NOISE", "RELAY"} <= phases
        await asyncio.sleep(0.5)
        models = json.loads(await (await loop.get_child(f"{idx}:Models")).read_value())
        assert set(models["models"]) == {"fotd", "sotd", "soztd", "toztd"}
        for kind, m in models["models"].items():  # the faceplate's Bode data: the band
            b = m["bode"]                            # the relay excited, continuous phase
            band = b["band"]
            assert band["source"] == "relay", kind
            assert b["w"][0] >= band["w_centre"] / 10.001 and b["w"][-1] <= 10.001 * band[
                "w_centre"], kind
            assert max(abs(d) for d in np.diff(b["phase_deg"])) < 30
        sug_k = await (await loop.get_child(f"{idx}:suggested_K")).read_value()
        sug_ms = await (await loop.get_child(f"{idx}:suggested_Ms")).read_value()
        assert sug_k > 0 and 1.0 < sug_ms < 3.0

        # a viewer and an anonymous client may read but neither write nor call
        viewer = await _connect(url, key, cert, "viewer", VIEWER_PASSWORD)
        anon = await _connect(url, key, cert)
        try:
            for other in (viewer, anon):
                other_loop = await _node(other, "Loops", "lower_tank")
                assert await (await other_loop.get_child(f"{idx}:state")).read_value() \
                    == "CONFIRM"
                with pytest.raises(ua.UaStatusCodeError):
                    await (await other_loop.get_child(f"{idx}:SP")).write_value(
                        ua.DataValue(ua.Variant(0.16, ua.VariantType.Double)))
                with pytest.raises(ua.UaStatusCodeError):
                    await other_loop.call_method(await other_loop.get_child(f"{idx}:Accept"))
        finally:
            await viewer.disconnect()
            await anon.disconnect()
        assert run.session.plan[0][0] == "CONFIRM" and run.session.r0 == 0.15

        # Accept: the suggestion is in force
        assert await loop.call_method(accept) == ""
        run.wait(lambda: run.session.plan[0][0] != "CONFIRM", 10, "the parameter change")
        assert math.isclose(run.session.pid.K, sug_k, rel_tol=1e-9)
        await sub.delete()
    finally:
        await client.disconnect()

    audit = [json.loads(line) for line in run.audit()]
    refused = [a for a in audit if a["outcome"] == "refused"]
    assert any(a["target"] == "lower_tank.K" and "outside its range" in a["reason"]
               and a["user"] == "operator" for a in refused)
    assert any(a["target"] == "login" and a["user"] == "operator" for a in refused)
    assert any(a["user"] == "anonymous" for a in refused)
    assert any(a["target"] == "lower_tank.accept" and a["outcome"] == "applied"
               and a["user"] == "operator" for a in audit)
    assert all(a["time"].endswith("Z") for a in audit)
