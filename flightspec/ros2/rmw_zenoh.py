"""The rmw_zenoh wire conventions, so `ros2 topic list/echo` (RMW_IMPLEMENTATION=rmw_zenoh_cpp) sees us.

Data key (one per topic):      <domain_id>/<fully_qualified_name without the leading '/'>/<dds type>/<type hash>
    e.g. 0/v0/odom/nav_msgs::msg::dds_::Odometry_/RIHS01_3cc97dc7...
Liveliness tokens (discovery; the ROS 2 graph is built from these alone):
    node       @ros2_lv/<domain>/<zid>/<nid>/<nid>/NN/<enclave>/<namespace>/<node>
    publisher  @ros2_lv/<domain>/<zid>/<nid>/<eid>/MP/<enclave>/<namespace>/<node>/<topic>/<dds type>/<hash>/<qos>
  names are "mangled" (every '/' becomes '%'; an empty namespace or enclave is '%'),
  <zid> is the zenoh session id in hex, <nid>/<eid> small integers unique in the session.
QoS string: six ':'-separated fields (reliability : durability : history,depth : deadline s,ns :
  lifespan s,ns : liveliness,lease s,lease ns), each empty where it equals rmw_zenoh's default
  (reliable, volatile, keep-last 42, infinite durations, automatic liveliness); so reliable,
  volatile, keep-last 10 is '::,10:,:,:,,'.
Attachment on every sample (33 bytes): sequence number int64 LE, source timestamp int64 LE
  (ns since the Unix epoch), one byte 16 (the gid's length), the 16-byte publisher gid.
  The gid is XXH3-128 of the publisher's liveliness key (low 64 bits first, each little-endian),
  as rmw_zenoh derives it.
CDR payloads carry their 4-byte encapsulation header (00 01 00 00: little-endian CDR).
"""

from __future__ import annotations

import itertools
import struct
import threading
from dataclasses import dataclass

ADMIN_SPACE = "@ros2_lv"
NODE, PUBLISHER, SUBSCRIPTION = "NN", "MP", "MS"
GID_SIZE = 16
ATTACHMENT_SIZE = 8 + 8 + 1 + GID_SIZE

# rmw_qos_*_policy_e values
RELIABLE, BEST_EFFORT = 1, 2
VOLATILE, TRANSIENT_LOCAL = 2, 1
KEEP_LAST, KEEP_ALL = 1, 2
_DEFAULT_QOS = {"reliability": RELIABLE, "durability": VOLATILE, "history": KEEP_LAST, "depth": 42}


class Ros2NameError(ValueError):
    """A ROS 2 name (node, namespace, topic) that rmw_zenoh could not carry."""


def mangle(name: str) -> str:
    """'/' -> '%' (a liveliness key chunk cannot hold '/'); an empty name becomes '%'."""
    return name.replace("/", "%") if name else "%"


def demangle(chunk: str) -> str:
    return chunk.replace("%", "/")


def dds_type_name(msgtype: str) -> str:
    """'nav_msgs/msg/Odometry' -> 'nav_msgs::msg::dds_::Odometry_' (the name DDS/CDR uses)."""
    pkg, kind, name = msgtype.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def check_name(name: str, what: str) -> str:
    """Fully qualified ROS 2 names: '/' + tokens of letters, digits and '_', not starting with a digit."""
    if not name.startswith("/") or name.endswith("/") and name != "/" or "//" in name:
        raise Ros2NameError(f"{what} {name!r}: must start with '/', with no empty or trailing token")
    for token in filter(None, name.split("/")):
        if not (token.replace("_", "a").isalnum() and token.isascii()) or token[0].isdigit():
            raise Ros2NameError(
                f"{what} {name!r}: token {token!r} must be letters, digits and '_', not starting with a digit"
            )
    return name


def check_domain_id(domain_id) -> int:
    if isinstance(domain_id, bool) or not isinstance(domain_id, int) or not 0 <= domain_id <= 232:
        raise Ros2NameError(f"ROS domain id {domain_id!r}: must be an integer 0-232")
    return domain_id


def topic_keyexpr(domain_id: int, fq_topic: str, msgtype: str, type_hash: str) -> str:
    return f"{int(domain_id)}/{fq_topic.strip('/')}/{dds_type_name(msgtype)}/{type_hash}"


def qos_keyexpr(
    reliability: int = RELIABLE, durability: int = VOLATILE, history: int = KEEP_LAST, depth: int = 10
) -> str:
    def field(value, key):
        return "" if value == _DEFAULT_QOS[key] else str(value)

    return (
        f"{field(reliability, 'reliability')}:{field(durability, 'durability')}:"
        f"{field(history, 'history')},{field(depth, 'depth')}:,:,:,,"
    )


def node_token(domain_id: int, zid: str, nid: int, namespace: str, node: str, enclave: str = "") -> str:
    return f"{ADMIN_SPACE}/{int(domain_id)}/{zid}/{nid}/{nid}/{NODE}/{mangle(enclave)}/{mangle(namespace)}/{node}"


def entity_token(
    domain_id: int,
    zid: str,
    nid: int,
    eid: int,
    kind: str,
    namespace: str,
    node: str,
    fq_topic: str,
    msgtype: str,
    type_hash: str,
    qos: str,
    enclave: str = "",
) -> str:
    return (
        f"{ADMIN_SPACE}/{int(domain_id)}/{zid}/{nid}/{eid}/{kind}/{mangle(enclave)}/{mangle(namespace)}/"
        f"{node}/{mangle(fq_topic)}/{dds_type_name(msgtype)}/{type_hash}/{qos}"
    )


def gid_of(token: str) -> bytes:
    """The 16-byte gid rmw_zenoh derives from an entity's liveliness key: XXH3-128, low half first."""
    import xxhash

    return xxhash.xxh3_128_intdigest(token.encode()).to_bytes(GID_SIZE, "little")


def encode_attachment(sequence_number: int, source_timestamp_ns: int, gid: bytes) -> bytes:
    if len(gid) != GID_SIZE:
        raise ValueError(f"gid must be {GID_SIZE} bytes, got {len(gid)}")
    return struct.pack("<qqB", int(sequence_number), int(source_timestamp_ns), GID_SIZE) + bytes(gid)


@dataclass(frozen=True)
class Attachment:
    sequence_number: int
    source_timestamp_ns: int
    gid: bytes


def decode_attachment(data: bytes) -> Attachment:
    if len(data) != ATTACHMENT_SIZE or data[16] != GID_SIZE:
        raise ValueError(f"not an rmw_zenoh attachment: {len(data)} bytes")
    seq, stamp, _ = struct.unpack_from("<qqB", data)
    return Attachment(seq, stamp, bytes(data[17:]))


class Ros2Publisher:
    """One ROS 2 publisher: a zenoh publisher on the topic key plus its MP liveliness token."""

    def __init__(self, zenoh_publisher, token, keyexpr: str, liveliness_key: str, msgtype: str, fq_topic: str):
        self._pub = zenoh_publisher
        self._token = token
        self.keyexpr = keyexpr
        self.liveliness_key = liveliness_key
        self.msgtype = msgtype
        self.topic = fq_topic
        self.gid = gid_of(liveliness_key)
        self.sequence_number = 0
        self._lock = threading.Lock()

    def put(self, cdr: bytes, stamp_ns: int) -> None:
        with self._lock:
            self.sequence_number += 1
            seq = self.sequence_number
        self._pub.put(cdr, attachment=encode_attachment(seq, stamp_ns, self.gid))

    def undeclare(self) -> None:
        for obj in (self._token, self._pub):
            try:
                obj.undeclare()
            except Exception:
                pass


class Ros2Node:
    """A ROS 2 node on an open zenoh session (the caller owns the session).

    Constructing does no I/O; open() declares the node's NN token, publisher() one MP token
    and zenoh publisher per topic. Publishers drop under congestion (telemetry never blocks)."""

    def __init__(self, session, name: str, namespace: str = "/", domain_id: int = 0, qos: str | None = None):
        check_name("/" + name, "node name")
        if "/" in name:
            raise Ros2NameError(f"node name {name!r}: one token, no '/'")
        self.namespace = check_name(namespace, "namespace")
        self.name = name
        self.domain_id = check_domain_id(domain_id)
        self.qos = qos or qos_keyexpr()
        self._session = session
        self._ids = itertools.count(10)  # entity ids within the node (rmw_zenoh starts after the node's)
        self._node_token = None
        self.publishers: list[Ros2Publisher] = []
        self.zid = ""
        self.nid = 0

    def open(self) -> Ros2Node:
        self.zid = str(self._session.zid())
        self._node_token = self._session.liveliness().declare_token(self.node_token)
        return self

    @property
    def node_token(self) -> str:
        return node_token(self.domain_id, self.zid, self.nid, self._ns_for_token, self.name)

    @property
    def _ns_for_token(self) -> str:
        return "" if self.namespace == "/" else self.namespace

    def resolve(self, topic: str) -> str:
        """A relative topic name -> fully qualified under the node's namespace."""
        if topic.startswith("/"):
            return check_name(topic, "topic")
        return check_name(f"{self._ns_for_token}/{topic}", "topic")

    def publisher(self, topic: str, msgtype: str, type_hash: str) -> Ros2Publisher:
        import zenoh

        fq = self.resolve(topic)
        key = topic_keyexpr(self.domain_id, fq, msgtype, type_hash)
        token_key = entity_token(
            self.domain_id,
            self.zid,
            self.nid,
            next(self._ids),
            PUBLISHER,
            self._ns_for_token,
            self.name,
            fq,
            msgtype,
            type_hash,
            self.qos,
        )
        zpub = self._session.declare_publisher(key, congestion_control=zenoh.CongestionControl.DROP)
        token = self._session.liveliness().declare_token(token_key)
        pub = Ros2Publisher(zpub, token, key, token_key, msgtype, fq)
        self.publishers.append(pub)
        return pub

    def close(self) -> None:
        for pub in self.publishers:
            pub.undeclare()
        self.publishers = []
        if self._node_token is not None:
            try:
                self._node_token.undeclare()
            except Exception:
                pass
            self._node_token = None
