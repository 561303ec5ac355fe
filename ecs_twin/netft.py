"""An ATI NetFT box, emulated: the RDT protocol over UDP on 127.0.0.1.

Protocol (ATI 9620-05-NET FT manual, "Raw Data Transfer"): the client sends an 8-byte request
  uint16 header = 0x1234, uint16 command, uint32 sample_count (0 = until stopped), all big-endian;
the box answers each sample with a 36-byte record
  uint32 rdt_sequence, uint32 ft_sequence, uint32 status, int32 Fx, Fy, Fz, Tx, Ty, Tz (counts), big-endian.
Force = counts / counts_per_force; torque = counts / counts_per_torque.

Like the real box it serves its configuration page, GET /netftapi2.xml over HTTP, where clients read the
calibration: <prodname>, <cfgcpf> and <cfgcpt> (counts per force and torque unit), <scfgfu> and <scfgtu> (the units).
"""
from __future__ import annotations

import html
import http.server
import socket
import struct
import threading

import numpy as np

RDT_HEADER = 0x1234
CMD_STOP = 0x0000
CMD_START_REALTIME = 0x0002
CMD_START_BUFFERED = 0x0003
CMD_SET_SOFTWARE_BIAS = 0x0042
REQUEST = struct.Struct("!HHI")
RECORD = struct.Struct("!3I6i")
INT32_MAX = 2**31 - 1
UINT32_MOD = 2**32


class RdtError(ValueError):
    """A malformed RDT packet."""


def encode_request(command: int, sample_count: int = 0) -> bytes:
    return REQUEST.pack(RDT_HEADER, command, sample_count)


def decode_request(packet: bytes) -> tuple[int, int]:
    if len(packet) != REQUEST.size:
        raise RdtError(f"RDT request must be {REQUEST.size} bytes, got {len(packet)}")
    header, command, count = REQUEST.unpack(packet)
    if header != RDT_HEADER:
        raise RdtError(f"RDT request header {header:#06x}, expected {RDT_HEADER:#06x}")
    return command, count


def wrench_to_counts(wrench: np.ndarray, counts_per_force: float, counts_per_torque: float) -> np.ndarray:
    scale = np.array([counts_per_force] * 3 + [counts_per_torque] * 3)
    return np.clip(np.round(np.asarray(wrench, float) * scale), -INT32_MAX, INT32_MAX).astype(np.int64)


def encode_record(rdt_sequence: int, ft_sequence: int, status: int, counts) -> bytes:
    return RECORD.pack(rdt_sequence % UINT32_MOD, ft_sequence % UINT32_MOD, status % UINT32_MOD,
                       *(int(c) for c in counts))


def decode_record(packet: bytes, counts_per_force: float, counts_per_torque: float):
    """-> (rdt_sequence, ft_sequence, status, wrench (6,) in N and N*m)."""
    if len(packet) != RECORD.size:
        raise RdtError(f"RDT record must be {RECORD.size} bytes, got {len(packet)}")
    rdt, ft, status, *counts = RECORD.unpack(packet)
    scale = np.array([counts_per_force] * 3 + [counts_per_torque] * 3)
    return rdt, ft, status, np.asarray(counts, float) / scale


CONFIGURATION_PAGE = "/netftapi2.xml"
# The twin's box reports newtons and newton-metres (ATI boxes may be set to others: N-mm, lbf, ...).
FORCE_UNIT, TORQUE_UNIT = "N", "N-m"


def configuration_xml(product_name: str, counts_per_force: float, counts_per_torque: float) -> str:
    return (f"<?xml version=\"1.0\"?>\n<netft><prodname>{html.escape(product_name)}</prodname>"
            f"<cfgcpf>{counts_per_force:.17g}</cfgcpf><cfgcpt>{counts_per_torque:.17g}</cfgcpt>"
            f"<scfgfu>{FORCE_UNIT}</scfgfu><scfgtu>{TORQUE_UNIT}</scfgtu></netft>\n")


class _ConfigurationServer(http.server.ThreadingHTTPServer):
    daemon_threads = True
    page = b""


class _ConfigurationHandler(http.server.BaseHTTPRequestHandler):
    def do_GET(self):  # noqa: N802 (http.server's name)
        if self.path.split("?")[0] != CONFIGURATION_PAGE:
            self.send_error(404)
            return
        self.send_response(200)
        self.send_header("Content-Type", "text/xml")
        self.send_header("Content-Length", str(len(self.server.page)))
        self.end_headers()
        self.wfile.write(self.server.page)

    def log_message(self, *args):  # a client's every request is not the twin's news
        pass


class NetFtEmulator:
    """Serves RDT on a UDP socket and the configuration page on a TCP port (a thread of its own, so a client can read
    the calibration while the twin is still loading). Call poll() often and publish(wrench) at the sensor rate.

    Streams to whoever sent the last start command, until a stop command or sample_count records.
    The software bias command zeroes the current reading, as the real box does.
    """

    def __init__(self, port: int, counts_per_force: float, counts_per_torque: float, host: str = "127.0.0.1",
                 http_port: int | None = None, product_name: str = "ecs twin Net F/T"):
        self.cpf, self.cpt = counts_per_force, counts_per_torque
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        try:
            self.http = _ConfigurationServer((host, self.port if http_port is None else http_port),
                                             _ConfigurationHandler)
        except OSError:
            self.sock.close()
            raise
        self.http.page = configuration_xml(product_name, counts_per_force, counts_per_torque).encode()
        self.http_port = self.http.server_address[1]
        self._http_thread = threading.Thread(target=self.http.serve_forever, kwargs={"poll_interval": 0.2},
                                             name="netft-http", daemon=True)
        self._http_thread.start()
        self.client = None
        self.remaining = 0  # records left to send; -1 = unlimited
        self.rdt_sequence = 0
        self.ft_sequence = 0
        self.status = 0
        self.software_bias = np.zeros(6)
        self.last_wrench = np.zeros(6)
        self.rejected = 0  # malformed requests, counted and ignored

    def poll(self) -> None:
        while True:
            try:
                packet, addr = self.sock.recvfrom(64)
            except BlockingIOError:
                return
            try:
                command, count = decode_request(packet)
            except RdtError:
                self.rejected += 1
                continue
            if command in (CMD_START_REALTIME, CMD_START_BUFFERED):
                self.client, self.remaining = addr, (count if count else -1)
            elif command == CMD_STOP:
                self.client, self.remaining = None, 0
            elif command == CMD_SET_SOFTWARE_BIAS:
                self.software_bias = self.last_wrench.copy()
            else:
                self.rejected += 1

    @property
    def streaming(self) -> bool:
        return self.client is not None and self.remaining != 0

    def publish(self, wrench: np.ndarray) -> None:
        """One sensor sample; sent if a client is streaming. Sequence numbers advance regardless, like the box's."""
        self.last_wrench = np.asarray(wrench, float)
        self.ft_sequence += 1
        if not self.streaming:
            return
        self.rdt_sequence += 1
        counts = wrench_to_counts(self.last_wrench - self.software_bias, self.cpf, self.cpt)
        try:
            self.sock.sendto(encode_record(self.rdt_sequence, self.ft_sequence, self.status, counts), self.client)
        except OSError:
            return
        if self.remaining > 0:
            self.remaining -= 1

    def close(self) -> None:
        self.http.shutdown()
        self.http.server_close()
        self.sock.close()
