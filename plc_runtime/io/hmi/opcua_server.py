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
no Call).

Every client write and call goes through :meth:`HmiCore.submit` and is answered only when
the runtime has applied or refused it: Good means applied; a refusal is the Bad status of
its kind (:data:`STATUS`: BadUserAccessDenied, BadNotWritable, BadTypeMismatch (the
variant is not the variable's DataType, from its IEC type), BadOutOfRange, BadInvalidState
(the session refused it in its present step), BadTimeout, ...) and nothing changes.  A
refused method call also returns the reason as its String output.  Each attempt is one
line of the audit log.
"""

from __future__ import annotations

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
from asyncua.server.address_space import AttributeService
from asyncua.ua.ua_binary import struct_from_binary

from plc_runtime.io.hmi.faceplate import (
    ACCESS,
    COMMAND,
    INTERNAL,
    MALFORMED,
    RANGE,
    READ_ONLY,
    STATE,
    TIMEOUT,
    TYPE,
    UNKNOWN,
    UNREACHABLE,
    FieldSpec,
    Refusal,
)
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
_VARIANT = {"REAL": ua.VariantType.Double, "LREAL": ua.VariantType.Double,
            "BOOL": ua.VariantType.Boolean, "INT": ua.VariantType.Int16,
            "DINT": ua.VariantType.Int32, "STRING": ua.VariantType.String}
"""The OPC UA DataType of each IEC type (REAL as Double: the runtime computes in double)."""
STATUS = {ACCESS: ua.StatusCodes.BadUserAccessDenied, READ_ONLY: ua.StatusCodes.BadNotWritable,
          UNKNOWN: ua.StatusCodes.BadNodeIdUnknown, TYPE: ua.StatusCodes.BadTypeMismatch,
          RANGE: ua.StatusCodes.BadOutOfRange, STATE: ua.StatusCodes.BadInvalidState,
          TIMEOUT: ua.StatusCodes.BadTimeout, UNREACHABLE: ua.StatusCodes.BadServerHalted,
          MALFORMED: ua.StatusCodes.BadInvalidArgument, INTERNAL: ua.StatusCodes.BadInternalError}
"""The OPC UA status of each kind of refused write or call (faceplate.REFUSAL_KINDS)."""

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

    def __init__(self, core: Any, targets: dict[Any, str]) -> None:
        self.core = core
        self.targets = targets  # node id -> audit target (variables and methods)
        self._user_ids = {NodeId(i) for i in USER_TYPES}

    def check_validity(self, user: Any, action_type_id: Any, body: Any) -> bool:
        CURRENT_USER.set(user)
        if action_type_id not in self._user_ids:
            return False
        if user is None or user.role != UserRole.User:
            if action_type_id in _READ_ONLY_DENIED:
                name = getattr(user, "name", None) or "anonymous"
                reason = f"{name} has read-only access"
                for target, value in self._items(action_type_id, body):
                    self.core.audit.record(user=name, via="opcua", target=target, value=value,
                                           outcome="refused", reason=reason, kind=ACCESS)
                return False
        return True

    def _items(self, action_type_id: Any, body: Any) -> list[tuple[str, Any]]:
        """(target, value) of each write or call of a refused request (one audit line
        each); the request's kind when it holds none that can be named.  ``body`` is the
        request's undecoded rest: decoded here from a copy."""
        params: Any = None
        kinds = {NodeId(ua.ObjectIds.WriteRequest_Encoding_DefaultBinary): ua.WriteParameters,
                 NodeId(ua.ObjectIds.CallRequest_Encoding_DefaultBinary): ua.CallParameters}
        try:
            if action_type_id in kinds:
                params = struct_from_binary(kinds[action_type_id], body.copy())
        except Exception:  # an undecodable request is refused all the same
            params = None
        items: list[tuple[str, Any]] = []
        for wv in getattr(params, "NodesToWrite", None) or []:
            variant = wv.Value.Value if wv.Value is not None else None
            items.append((self.targets.get(wv.NodeId, wv.NodeId.to_string()),
                          variant.Value if variant is not None else None))
        for call in getattr(params, "MethodsToCall", None) or []:
            items.append((self.targets.get(call.MethodId, call.MethodId.to_string()), None))
        return items or [(_READ_ONLY_DENIED[action_type_id], None)]


class _Users:
    """asyncua user manager over the HMI's user directory."""

    def __init__(self, core: Any, anonymous: bool) -> None:
        self.core, self.anonymous = core, anonymous

    def get_user(self, iserver: Any, username: str | None = None, password: str | None = None,
                 certificate: Any = None) -> User | None:
        if username is None:
            if self.anonymous:
                return User(role=UserRole.Anonymous, name="anonymous")
            self.core.audit.record(user="anonymous", via="opcua", target="login", value=None,
                                   outcome="refused", reason="anonymous access is off",
                                   kind=ACCESS)
            return None
        role = self.core.users.authenticate(username, password)
        if role is None:
            self.core.audit.record(user=username, via="opcua", target="login", value=None,
                                   outcome="refused", reason="wrong user name or password",
                                   kind=ACCESS)
            return None
        return User(role=UserRole.User if role == OPERATOR else UserRole.Anonymous,
                    name=username)


def _who(user: User | None = None) -> tuple[str, str | None]:
    """(name, role) of the session's user (``user``, else the one of this request)."""
    user = user if user is not None else CURRENT_USER.get()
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
        self.fields: dict[Any, tuple[str | None, FieldSpec]] = {}  # node id -> field
        self.targets: dict[Any, str] = {}  # node id -> audit target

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
        server.iserver.attribute_service = _FaceplateWrites(server.iserver.aspace, self)
        url = f"opc.tcp://{self.host}:{self.port}/softplc/"
        server.set_endpoint(url)
        server.set_server_name("softplc HMI")
        await server.set_application_uri(uri)
        server.set_security_policy([ua.SecurityPolicyType.Basic256Sha256_SignAndEncrypt],
                                   permission_ruleset=cast(Any, HmiRuleset(self.core,
                                                                           self.targets)))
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
                    method = await obj.add_method(idx, spec.name.capitalize(),
                                                  self._method(loop, spec.name), [],
                                                  [ua.VariantType.String])
                    self.targets[method.nodeid] = f"{loop}.{spec.name}"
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
        initial: Any = {"BOOL": False, "INT": 0, "DINT": 0, "STRING": ""}.get(spec.type, 0.0)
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
        self.nodes[(loop, spec.name)] = var
        self.fields[var.nodeid] = (loop, spec)
        self.targets[var.nodeid] = f"{loop}.{spec.name}" if loop else f"image.{spec.name}"

    # --- client writes and calls -----------------------------------------------------------
    async def client_write(self, wv: ua.WriteValue, user: User | None) -> ua.StatusCode:
        """One client write to a faceplate variable: Good once the runtime applied it,
        else the Bad status of the refusal (one audit line either way)."""
        loop, spec = self.fields[wv.NodeId]
        name, role = _who(user)
        variant = wv.Value.Value if wv.Value is not None else None
        raw = variant.Value if variant is not None else None
        refusal: Refusal | None = None
        expected = _VARIANT.get(spec.type, ua.VariantType.Double)
        if wv.AttributeId != ua.AttributeIds.Value:
            refusal = Refusal(READ_ONLY, f"{spec.name}: only its Value is writable, not "
                                         f"{ua.AttributeIds(wv.AttributeId).name}")
        elif role == OPERATOR and spec.writable and (
                variant is None or variant.VariantType != expected or variant.is_array):
            got = "no value" if variant is None else (
                f"an array of {variant.VariantType.name}" if variant.is_array
                else f"a {variant.VariantType.name}")
            refusal = Refusal(TYPE, f"{spec.name} is a {spec.type} ({expected.name}); "
                                    f"{got} was written")
        if refusal is not None:
            self.core.refuse(name, "opcua", self.targets[wv.NodeId], raw, refusal)
        else:
            refusal = await self.core.submit(name, role, "opcua", loop, spec.name, raw)
        return _status(refusal)

    def _method(self, loop: str, name: str) -> Any:
        async def call(parent: Any, *args: Any) -> ua.CallMethodResult:
            user, role = _who()
            if args:
                refusal: Refusal | None = self.core.refuse(
                    user, "opcua", f"{loop}.{name}", [getattr(a, "Value", a) for a in args],
                    Refusal(MALFORMED, f"{name.capitalize()}() takes no arguments "
                                       f"({len(args)} given)"))
            else:
                refusal = await self.core.submit(user, role, "opcua", loop, name, True)
            result = ua.CallMethodResult()
            result.OutputArguments = [ua.Variant(refusal.reason if refusal else "",
                                                 ua.VariantType.String)]
            result.StatusCode = _status(refusal)
            return result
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
                if spec.type not in ("REAL", "LREAL"):
                    continue
                dv = ua.DataValue(ua.Variant(float("nan"), vt))
            else:
                dv = ua.DataValue(ua.Variant(_coerce(value, spec.type), vt))
            await self._write(node, None, vt, dv)

    async def _write(self, node: Any, value: Any, vt: Any, dv: Any = None) -> None:
        """The server's own update of a node (from the snapshot; not a client write)."""
        assert self.server is not None
        if dv is None:
            dv = ua.DataValue(ua.Variant(value, vt))
        await self.server.write_attribute_value(node.nodeid, dv)


_ADMIN = User(role=UserRole.Admin)  # asyncua's default: the server's own writes


class _FaceplateWrites(AttributeService):
    """asyncua's attribute service with the client writes to faceplate variables taken
    over (:meth:`OpcUaFaceplate.client_write`); any other node as asyncua does it (a
    client's write audited; the server's own internal ones, as the admin user, not)."""

    def __init__(self, aspace: Any, face: OpcUaFaceplate) -> None:
        super().__init__(aspace)
        self.face = face

    async def write(self, params: ua.WriteParameters,
                    user: User = _ADMIN) -> list[ua.StatusCode]:
        results: list[ua.StatusCode] = []
        for wv in params.NodesToWrite:
            if wv.NodeId in self.face.fields:
                results.append(await self.face.client_write(wv, user))
                continue
            (code,) = await super().write(ua.WriteParameters(NodesToWrite=[wv]), user=user)
            results.append(code)
            if user.role == UserRole.Admin:  # the server's own (its status, every second)
                continue
            name, _ = _who(user)
            variant = wv.Value.Value if wv.Value is not None else None
            self.face.core.audit.record(
                user=name, via="opcua", target=wv.NodeId.to_string(),
                value=variant.Value if variant is not None else None,
                outcome="applied" if code.is_good() else "refused",
                reason="" if code.is_good() else code.name, kind="" if code.is_good() else (
                    ACCESS if code.value == ua.StatusCodes.BadUserAccessDenied else READ_ONLY))
        return results


def _status(refusal: Refusal | None) -> ua.StatusCode:
    """Good for an applied write, else the Bad status of the refusal's kind."""
    code = ua.StatusCodes.Good if refusal is None else STATUS.get(
        refusal.kind, ua.StatusCodes.BadInvalidState)
    return ua.StatusCode(cast(Any, code))


def _coerce(value: Any, vtype: str) -> Any:
    if vtype in ("REAL", "LREAL"):
        return float(value)
    if vtype in ("INT", "DINT"):
        return int(value)
    if vtype == "BOOL":
        return bool(value)
    return str(value)


__all__ = ["NAMESPACE", "UNECE", "STATUS", "CURRENT_USER", "eu_information", "HmiRuleset",
           "OpcUaFaceplate"]
