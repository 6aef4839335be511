"""The OPC UA server (asyncua): the process image and one faceplate object per loop.

Address space (namespace ``urn:softplc:hmi``)::

    Objects/SoftPLC/Image/<variable>            every image variable (writable: whitelist)
    Objects/SoftPLC/Loops/<loop>/<field>        PV, SP, CV, mode, K, Ti, Td, b, state, ...
    Objects/SoftPLC/Loops/<loop>/Models         identified models, suggestion (JSON string)
    Objects/SoftPLC/Loops/<loop>/Start()        Abort(), Accept(), Reject(): -> String
                                                ('' when done, else why it was refused)

Variables carry their DataType, ``EngineeringUnits`` (EUInformation, UNECE codes) and, when
writable, ``EURange``.  Security: only Basic256Sha256 Sign & Encrypt; a self-signed
application certificate is created in the ``pki`` directory on first start; user names and
passwords (roles operator / viewer); anonymous off by default, at most read-only (no Write,
no Call).  A client write goes through :meth:`HmiCore.submit`'s checks: a read-only
variable gives BadUserAccessDenied/BadNotWritable, a value outside the range BadOutOfRange,
and nothing changes; the audit log says who, when and why.
"""

from __future__ import annotations

import asyncio
import contextvars
import json
import logging
import socket
from pathlib import Path
from typing import Any, cast

from asyncua import Server, ua
from asyncua.crypto.cert_gen import setup_self_signed_certificate
from asyncua.crypto.permission_rules import (
    USER_TYPES,
    PermissionRuleset,
    User,
    UserRole,
)
from asyncua.server.address_space import NodeData

from plc_runtime.io.hmi.faceplate import COMMAND, FieldSpec
from plc_runtime.io.hmi.security import OPERATOR, VIEWER

log = logging.getLogger("plc_runtime.hmi.opcua")

NAMESPACE = "urn:softplc:hmi"
_UNECE_NS = "http://www.opcfoundation.org/UA/units/un/cefact"
# unit symbol -> (UNECE common code, description); the UnitId is the code's bytes
UNECE = {"m": ("MTR", "metre"), "cm": ("CMT", "centimetre"), "mm": ("MMT", "millimetre"),
         "V": ("VLT", "volt"), "A": ("AMP", "ampere"), "s": ("SEC", "second"),
         "%": ("P1", "percent"), "m3/s": ("MQS", "cubic metre per second"),
         "Pa": ("PAL", "pascal"), "°C": ("CEL", "degree Celsius"), "Hz": ("HTZ", "hertz"),
         "rad/s": ("2A", "radian per second"), "m/s": ("MTS", "metre per second")}
_VARIANT = {"REAL": ua.VariantType.Double, "BOOL": ua.VariantType.Boolean,
            "INT": ua.VariantType.Int32, "STRING": ua.VariantType.String}

# asyncua's NodeId is typed with its own NewTypes (Int32, Int16, String): call it untyped
NodeId: Any = ua.NodeId

CURRENT_USER: contextvars.ContextVar[User | None] = contextvars.ContextVar("hmi_user",
                                                                           default=None)
_READ_ONLY_DENIED = {
    NodeId(ua.ObjectIds.WriteRequest_Encoding_DefaultBinary): "write request",
    NodeId(ua.ObjectIds.CallRequest_Encoding_DefaultBinary): "method call",
    NodeId(ua.ObjectIds.HistoryUpdateRequest_Encoding_DefaultBinary): "history update"}


def eu_information(symbol: str) -> ua.EUInformation:
    """EUInformation for a unit symbol: UNECE code where known, else UnitId -1."""
    code, desc = UNECE.get(symbol, ("", symbol))
    unit_id = -1
    if code:
        unit_id = 0
        for ch in code:
            unit_id = (unit_id << 8) | ord(ch)
    return ua.EUInformation(NamespaceUri=_UNECE_NS, UnitId=unit_id,
                            DisplayName=ua.LocalizedText(symbol),
                            Description=ua.LocalizedText(desc))


class HmiRuleset(PermissionRuleset):
    """Operators: the user services; viewers and anonymous: no Write, Call, HistoryUpdate.
    Remembers the session's user for the write and method handlers (per connection task)."""

    def __init__(self, core: Any) -> None:
        self.core = core
        self._user_ids = {NodeId(i) for i in USER_TYPES}

    def check_validity(self, user: Any, action_type_id: Any, body: Any) -> bool:
        CURRENT_USER.set(user)
        if action_type_id not in self._user_ids:
            return False
        if user is None or user.role != UserRole.User:
            if action_type_id in _READ_ONLY_DENIED:
                name = getattr(user, "name", None) or "anonymous"
                what = _READ_ONLY_DENIED[action_type_id]
                self.core.audit.record(user=name, via="opcua", target=what, value=None,
                                       outcome="refused", reason=f"{name} has read-only "
                                                                 "access")
                return False
        return True


class _Users:
    """asyncua user manager over the HMI's user directory."""

    def __init__(self, core: Any, anonymous: bool) -> None:
        self.core, self.anonymous = core, anonymous

    def get_user(self, iserver: Any, username: str | None = None, password: str | None = None,
                 certificate: Any = None) -> User | None:
        if username is None:
            return User(role=UserRole.Anonymous, name="anonymous") if self.anonymous else None
        role = self.core.users.authenticate(username, password)
        if role is None:
            self.core.audit.record(user=username, via="opcua", target="login", value=None,
                                   outcome="refused", reason="wrong user name or password")
            return None
        return User(role=UserRole.User if role == OPERATOR else UserRole.Anonymous,
                    name=username)


def _who() -> tuple[str, str | None]:
    user = CURRENT_USER.get()
    if user is None:
        return "anonymous", None
    name = user.name or "anonymous"
    if user.role == UserRole.User:
        return name, OPERATOR
    return name, VIEWER if user.name and user.name != "anonymous" else None


class OpcUaFaceplate:
    def __init__(self, core: Any, cfg: dict[str, Any]) -> None:
        self.core = core
        self.cfg = cfg
        ocfg = cfg["opcua"]
        self.host, self.port = cfg["host"], int(ocfg["port"])
        self.anonymous = ocfg.get("anonymous") == "read"
        self.pki = Path(ocfg["pki"])
        self.server: Server | None = None
        self.nodes: dict[tuple[str | None, str], Any] = {}   # (loop, field) -> node
        self.models_nodes: dict[str, Any] = {}
        self._cache: dict[Any, Any] = {}
        self._internal: set[int] = set()
        self._tasks: set[asyncio.Task[Any]] = set()

    async def start(self) -> str:
        self.pki.mkdir(parents=True, exist_ok=True, mode=0o700)
        key, cert = self.pki / "server_key.pem", self.pki / "server_cert.der"
        host_name = socket.gethostname()
        uri = f"urn:{host_name}:softplc:hmi"
        from cryptography.x509.oid import ExtendedKeyUsageOID

        await setup_self_signed_certificate(
            key, cert, uri, host_name,
            [ExtendedKeyUsageOID.CLIENT_AUTH, ExtendedKeyUsageOID.SERVER_AUTH],
            {"countryName": "SE", "organizationName": "softplc", "commonName": "softplc hmi"})
        key.chmod(0o600)
        server = Server(user_manager=cast(Any, _Users(self.core, self.anonymous)))
        await server.init()
        url = f"opc.tcp://{self.host}:{self.port}/softplc/"
        server.set_endpoint(url)
        server.set_server_name("softplc HMI")
        await server.set_application_uri(uri)
        server.set_security_policy([ua.SecurityPolicyType.Basic256Sha256_SignAndEncrypt],
                                   permission_ruleset=cast(Any, HmiRuleset(self.core)))
        tokens: list[type] = [ua.UserNameIdentityToken]
        if self.anonymous:
            tokens.append(ua.AnonymousIdentityToken)
        server.set_identity_tokens(tokens)
        await server.load_certificate(str(cert))
        await server.load_private_key(str(key))
        self.server = server
        idx = await server.register_namespace(NAMESPACE)
        self.idx = idx
        root = await server.nodes.objects.add_object(idx, "SoftPLC")
        image = await root.add_folder(idx, "Image")
        for spec in self.core.specs[None].values():
            await self._add_variable(image, None, spec, "image")
        loops = await root.add_folder(idx, "Loops")
        for loop, specs in self.core.specs.items():
            if loop is None:
                continue
            obj = await loops.add_object(idx, loop)
            for spec in specs.values():
                if spec.type == COMMAND:
                    await obj.add_method(idx, spec.name.capitalize(), self._method(loop, spec.name),
                                         [], [ua.VariantType.String])
                else:
                    await self._add_variable(obj, loop, spec, loop)
            self.models_nodes[loop] = await obj.add_variable(
                NodeId(f"{loop}.Models", idx), ua.QualifiedName("Models", idx), "{}",
                ua.VariantType.String)
        await server.start()
        self.core.on_snapshot.append(self.refresh)
        await self.refresh()
        return url

    async def stop(self) -> None:
        if self.server is not None:
            await self.server.stop()
            self.server = None

    async def _add_variable(self, parent: Any, loop: str | None, spec: FieldSpec,
                            path: str) -> None:
        idx = self.idx
        vt = _VARIANT.get(spec.type, ua.VariantType.Double)
        initial: Any = {"REAL": 0.0, "BOOL": False, "INT": 0, "STRING": ""}.get(spec.type, 0.0)
        nodeid = NodeId(f"{path}.{spec.name}", idx)
        var = await parent.add_variable(nodeid, ua.QualifiedName(spec.name, idx),
                                        ua.Variant(initial, vt))
        unit = self.core.unit(loop, spec)
        # the standard properties have their browse names in namespace 0
        if unit:
            await var.add_property(NodeId(f"{path}.{spec.name}.EngineeringUnits", idx),
                                   ua.QualifiedName("EngineeringUnits", 0),
                                   eu_information(unit),
                                   datatype=NodeId(ua.ObjectIds.EUInformation))
        if spec.writable:
            if spec.range is not None:
                await var.add_property(NodeId(f"{path}.{spec.name}.EURange", idx),
                                       ua.QualifiedName("EURange", 0),
                                       ua.Range(Low=spec.range[0], High=spec.range[1]),
                                       datatype=NodeId(ua.ObjectIds.Range))
            await var.set_writable(True)
        if spec.doc:
            await var.write_attribute(ua.AttributeIds.Description, ua.DataValue(
                ua.Variant(ua.LocalizedText(spec.doc), ua.VariantType.LocalizedText)))
        assert self.server is not None
        self.server.set_attribute_value_setter(var.nodeid, self._setter(loop, spec))
        self.nodes[(loop, spec.name)] = var

    # --- client writes and calls -----------------------------------------------------------
    def _setter(self, loop: str | None, spec: FieldSpec) -> Any:
        def setter(node: NodeData, attr: ua.AttributeIds, value: ua.DataValue) -> None:
            if id(value) in self._internal:  # our own refresh from the snapshot
                node.attributes[attr].value = value
                return
            user, role = _who()
            raw = value.Value.Value if value.Value is not None else None
            checked, reason = self.core.precheck(user, role, loop, spec.name, raw)
            if reason is not None:
                self.core.refuse(user, "opcua", loop, spec.name, raw, reason)
                code = (ua.StatusCodes.BadUserAccessDenied if role is None or "may not" in reason
                        else ua.StatusCodes.BadNotWritable if "read-only" in reason
                        else ua.StatusCodes.BadOutOfRange)
                raise ua.UaStatusCodeError(code)
            # queued; the node shows the value once the runtime has applied it (snapshot)
            fut = self.core.enqueue(user, "opcua", loop, spec.name, checked)
            self._keep(fut)
        return setter

    def _keep(self, fut: Any) -> None:
        task = asyncio.ensure_future(fut)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    def _method(self, loop: str, name: str) -> Any:
        async def call(parent: Any) -> list[ua.Variant]:
            user, role = _who()
            ok, reason = await self.core.submit(user, role, "opcua", loop, name, True)
            return [ua.Variant("" if ok else reason, ua.VariantType.String)]
        return call

    # --- the snapshot into the address space ---------------------------------------------------
    async def refresh(self) -> None:
        server = self.server
        if server is None:
            return
        snap = self.core.snap
        updates: list[tuple[Any, Any, FieldSpec]] = []
        for name, value in snap.get("image", {}).items():
            updates.append((self.nodes.get((None, name)), value, self.core.specs[None][name]))
        for loop, state in snap.get("loops", {}).items():
            specs = self.core.specs[loop]
            for name, value in state.items():
                spec = specs.get(name)
                if spec is not None:
                    updates.append((self.nodes.get((loop, name)), value, spec))
            info = self.core.info.get(loop)
            if info is not None and self._cache.get(("models", loop)) != info.get("version"):
                self._cache[("models", loop)] = info.get("version")
                await self._write(self.models_nodes[loop], json.dumps(info),
                                  ua.VariantType.String)
        for node, value, spec in updates:
            if node is None or self._cache.get(node.nodeid) == value:
                continue
            self._cache[node.nodeid] = value
            vt = _VARIANT.get(spec.type, ua.VariantType.Double)
            if value is None:  # not known (NaN in the runtime)
                if spec.type != "REAL":
                    continue
                dv = ua.DataValue(ua.Variant(float("nan"), vt))
            else:
                dv = ua.DataValue(ua.Variant(_coerce(value, spec.type), vt))
            await self._write(node, None, vt, dv)

    async def _write(self, node: Any, value: Any, vt: Any, dv: Any = None) -> None:
        assert self.server is not None
        if dv is None:
            dv = ua.DataValue(ua.Variant(value, vt))
        self._internal.add(id(dv))
        try:
            await self.server.write_attribute_value(node.nodeid, dv)
        finally:
            self._internal.discard(id(dv))


def _coerce(value: Any, vtype: str) -> Any:
    if vtype == "REAL":
        return float(value)
    if vtype == "INT":
        return int(value)
    if vtype == "BOOL":
        return bool(value)
    return str(value)


__all__ = ["NAMESPACE", "UNECE", "CURRENT_USER", "eu_information", "HmiRuleset",
           "OpcUaFaceplate"]
