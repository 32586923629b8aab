"""``uam run --secure``: a per-run CA, a certificate per process, and how each process joins.

No rclpy. Two back ends, chosen by what the installed ROS 2 can do (:func:`detect_backend`):

- ``sros2``: a system ROS 2 Jazzy whose Fast DDS has the DDS Security plugins. Every process
  runs in its own SROS2 enclave (``ROS_SECURITY_KEYSTORE``, ``ROS_SECURITY_ENCLAVE_OVERRIDE``,
  ``ROS_SECURITY_STRATEGY=Enforce``): authentication, access control and encryption by DDS
  Security itself.
- ``tls``: the PyPI wheels, whose Fast DDS 2.14 has no DDS Security plugins but does have TLS
  over TCP (it links OpenSSL). Every process gets a Fast DDS XML profile
  (``FASTRTPS_DEFAULT_PROFILES_FILE``) with one TCPv4 transport, TLS on, the builtin UDP and
  shared-memory transports off, and an OpenSSL configuration (``OPENSSL_CONF``) that makes both
  ends of every connection present a certificate signed by the run's CA (Fast DDS alone does not
  ask the connecting side for one: config/dds/openssl.cnf says why). A participant without such
  a certificate cannot open a connection to any process of the run, so it neither sees nor
  sends anything.

Where neither works, :func:`detect_backend` raises :class:`SecurityUnavailable` saying why.

Both back ends use one keystore, in the layout of SROS2 (``ros2 security create_keystore`` and
``create_enclave``): ``public/ca.cert.pem`` (with ``identity_ca`` / ``permissions_ca`` links),
``private/ca.key.pem``, ``enclaves/governance.{xml,p7s}`` and per enclave ``enclaves/uam/<name>/``
with ``cert.pem``, ``key.pem``, the CA links, ``governance.p7s`` and ``permissions.{xml,p7s}``.
The TLS transport uses ``cert.pem``, ``key.pem`` and ``identity_ca.cert.pem`` of the enclave.

Ports (TLS back end): TCP has no multicast discovery, so every participant is told where the
others listen. Each process of a run listens on its own TCP port on the loopback address (free
ports below the ephemeral range, picked when the run is prepared), and process k dials
processes 0..k-1: one connection per pair (Fast DDS 2.14 drops both when two participants dial
each other). The map is written to ``<run>/dds/secure_run.json``. Only the processes named when
the run is prepared take part; ``python -m uam_tools.security exec RUN NAME -- CMD`` starts one
of them by hand.

The launcher's side::

    secure = prepare_secure_run(run_dir, ['recorder', 'guidance', 'avoid0', 'sim'])
    for spec in specs:
        spec.env.update(secure.environment(spec.name))
"""

import argparse
import dataclasses
import datetime
import json
import mmap
import os
import pathlib
import random
import re
import socket
import sys
import xml.etree.ElementTree as ET

TLS = 'tls'
SROS2 = 'sros2'
BACKENDS = (TLS, SROS2)
ENCLAVE_ROOT = '/uam'
CONFIG_DIR = 'config/dds'
PROFILE_TEMPLATE = 'tls_participant.xml'
OPENSSL_CONFIG = 'openssl.cnf'
LOOPBACK = '127.0.0.1'
CA_COMMON_NAME = 'uam-atm run CA'
CERT_VALIDITY = datetime.timedelta(days=30)
_NAME = re.compile(r'^[A-Za-z][A-Za-z0-9_]*$')
_FASTDDS_NS = 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'

# What the Fast DDS / rmw libraries contain when they are built with the feature. Checked in the
# binaries themselves, so the answer holds for the libraries the processes will load.
_TLS_MARKERS = (b'VERIFY_FAIL_IF_NO_PEER_CERT', b'SSL_CTX_new')
_DDS_SECURITY_MARKER = b'builtin.PKI-DH'
_RMW_WITHOUT_SECURITY = b"doesn't have the security libraries"


class SecurityUnavailable(RuntimeError):
    """Neither SROS2 enclaves nor TLS over TCP can secure a run with this ROS 2 installation."""


@dataclasses.dataclass(frozen=True)
class Backend:
    """How a run is secured.

    Attributes:
        kind: ``'tls'`` or ``'sros2'``.
        detail: the evidence, e.g. the library that has the TLS transport.
    """

    kind: str
    detail: str


@dataclasses.dataclass(frozen=True)
class Participant:
    """One process of a secured run.

    Attributes:
        name: the process name the launcher uses, e.g. ``'sim'``.
        enclave: its SROS2 enclave, e.g. ``'/uam/sim'``.
        enclave_dir: the enclave's directory in the keystore (cert.pem, key.pem, ...).
        port: TCP port it listens on (TLS back end; 0 for SROS2).
        profile: its Fast DDS XML profile (TLS back end; None for SROS2).
    """

    name: str
    enclave: str
    enclave_dir: pathlib.Path
    port: int
    profile: pathlib.Path | None


@dataclasses.dataclass(frozen=True)
class SecureRun:
    """A prepared secured run: keystore, back end and every process's way in."""

    backend: Backend
    keystore: pathlib.Path
    participants: dict[str, Participant]
    openssl_conf: pathlib.Path | None = None

    def save(self, path: pathlib.Path, **extra) -> None:
        """Write the run's description (back end, keystore, every process's enclave, port and
        profile) as JSON to ``path``.
        """
        path.parent.mkdir(parents=True, exist_ok=True)
        description = {
            'backend': self.backend.kind, 'detail': self.backend.detail, **extra,
            'keystore': str(self.keystore),
            'openssl_conf': str(self.openssl_conf) if self.openssl_conf else None,
            'participants': {n: {'enclave': p.enclave, 'enclave_dir': str(p.enclave_dir),
                                 'port': p.port,
                                 'profile': str(p.profile) if p.profile else None}
                             for n, p in self.participants.items()}}
        path.write_text(json.dumps(description, indent=2) + '\n')

    def environment(self, name: str) -> dict[str, str]:
        """Environment variables the process ``name`` must be started with (on top of the
        launcher's own environment).

        Raises:
            KeyError: ``name`` was not among the participants the run was prepared for.
        """
        participant = self.participants[name]
        env = {'RMW_IMPLEMENTATION': 'rmw_fastrtps_cpp', 'UAM_SECURE': self.backend.kind,
               'UAM_SECURE_ENCLAVE': participant.enclave}
        if self.backend.kind == SROS2:
            env.update(ROS_SECURITY_ENABLE='true', ROS_SECURITY_STRATEGY='Enforce',
                       ROS_SECURITY_KEYSTORE=str(self.keystore),
                       ROS_SECURITY_ENCLAVE_OVERRIDE=participant.enclave)
            return env
        assert participant.profile is not None
        assert self.openssl_conf is not None
        env.update(
            # Fast DDS 2.x reads FASTRTPS_DEFAULT_PROFILES_FILE; 3.x FASTDDS_DEFAULT_PROFILES_FILE.
            FASTRTPS_DEFAULT_PROFILES_FILE=str(participant.profile),
            FASTDDS_DEFAULT_PROFILES_FILE=str(participant.profile),
            # Makes the accepting side of every TLS connection require the peer's certificate
            # (config/dds/openssl.cnf says why Fast DDS alone does not).
            OPENSSL_CONF=str(self.openssl_conf),
            # The participant QoS comes from the profile; topic QoS stays the project's own.
            RMW_FASTRTPS_USE_QOS_FROM_XML='0',
            # With these wheels DDS Security would fail node creation. LOCALHOST would make rmw
            # add a UDP locator and peer; nothing may add UDP peers or a discovery server.
            ROS_SECURITY_ENABLE='false', ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET',
            ROS_STATIC_PEERS='', ROS_DISCOVERY_SERVER='')
        return env


# -- what this installation can do ---------------------------------------------------------------
def library_dirs(environ: dict[str, str] | None = None) -> list[pathlib.Path]:
    """Directories the ROS libraries are loaded from: ``LD_LIBRARY_PATH``, then ``lib/`` of
    every ``AMENT_PREFIX_PATH`` prefix (the PyPI wheels' venv is such a prefix).
    """
    environ = dict(os.environ) if environ is None else environ
    dirs = [pathlib.Path(p) for p in environ.get('LD_LIBRARY_PATH', '').split(os.pathsep) if p]
    dirs += [pathlib.Path(p) / 'lib' for p in environ.get('AMENT_PREFIX_PATH', '').split(
        os.pathsep) if p]
    unique = []
    for directory in dirs:
        if directory not in unique and directory.is_dir():
            unique.append(directory)
    return unique


def find_library(stem: str, dirs: list[pathlib.Path]) -> pathlib.Path | None:
    """The first ``<stem>.so`` (or versioned ``<stem>.so.*``) in ``dirs``."""
    for directory in dirs:
        for candidate in [directory / f'{stem}.so', *sorted(directory.glob(f'{stem}.so.*'))]:
            if candidate.is_file():
                return candidate
    return None


def _contains(path: pathlib.Path, *markers: bytes) -> bool:
    with open(path, 'rb') as binary:
        if os.fstat(binary.fileno()).st_size == 0:
            return False
        with mmap.mmap(binary.fileno(), 0, access=mmap.ACCESS_READ) as data:
            return all(data.find(marker) >= 0 for marker in markers)


def detect_backend(environ: dict[str, str] | None = None,
                   dirs: list[pathlib.Path] | None = None) -> Backend:
    """The way this ROS 2 installation can secure a run: SROS2 where DDS Security is there,
    else Fast DDS TLS over TCP.

    Args:
        environ: environment to judge (default ``os.environ``).
        dirs: library directories to search (default :func:`library_dirs` of ``environ``).

    Raises:
        SecurityUnavailable: neither works; the message says what is missing where.
    """
    environ = dict(os.environ) if environ is None else environ
    dirs = library_dirs(environ) if dirs is None else dirs
    fastrtps = find_library('libfastrtps', dirs)
    if fastrtps is None:
        raise SecurityUnavailable(
            'no Fast DDS library (libfastrtps.so) in LD_LIBRARY_PATH or the lib/ of '
            f'AMENT_PREFIX_PATH ({", ".join(map(str, dirs)) or "empty"}); source the workspace '
            'first (source scripts/env.sh)')
    rmw = find_library('librmw_fastrtps_shared_cpp', dirs)
    if (environ.get('ROS_DISTRO') == 'jazzy' and rmw is not None
            and _contains(fastrtps, _DDS_SECURITY_MARKER)
            and not _contains(rmw, _RMW_WITHOUT_SECURITY)):
        return Backend(SROS2, f'DDS Security plugins in {fastrtps}, enabled in {rmw}')
    if _contains(fastrtps, *_TLS_MARKERS):
        return Backend(TLS, f'Fast DDS TLS over TCP in {fastrtps} (no DDS Security plugins)')
    raise SecurityUnavailable(
        f'{fastrtps} has neither the DDS Security plugins (no {_DDS_SECURITY_MARKER.decode()}) '
        'nor the TLS transport (no OpenSSL / VERIFY_FAIL_IF_NO_PEER_CERT in it): this Fast '
        'DDS cannot authenticate participants. Use a ROS 2 Jazzy with DDS Security (Fast DDS '
        'built with -DSECURITY=ON) or a Fast DDS built with TLS')


# -- keystore (SROS2 layout) ---------------------------------------------------------------------
def _write_private(path: pathlib.Path, data: bytes) -> None:
    """Write a file only its owner can read (keys)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, 'wb') as out:
        out.write(data)


def _link(target: str, link: pathlib.Path) -> None:
    if link.is_symlink() or link.exists():
        link.unlink()
    link.symlink_to(target)


def _key_and_cert(common_name, ca_key=None, ca_cert=None, not_before=None):
    """An EC P-256 key (DDS Security 9.3.1: prime256v1) and its X.509 certificate.

    A CA certificate when ``ca_key`` is None (self-signed), else a participant certificate
    signed by ``ca_key``, usable as TLS server and client (each participant is both).
    """
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    key = ec.generate_private_key(ec.SECP256R1())
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])
    is_ca = ca_key is None
    now = not_before or datetime.datetime.now(datetime.UTC)
    builder = (x509.CertificateBuilder()
               .subject_name(subject)
               .issuer_name(subject if is_ca else ca_cert.subject)
               .public_key(key.public_key())
               .serial_number(x509.random_serial_number())
               .not_valid_before(now - datetime.timedelta(minutes=5))
               .not_valid_after(now + CERT_VALIDITY)
               .add_extension(x509.BasicConstraints(ca=is_ca, path_length=0 if is_ca else None),
                              critical=True))
    if is_ca:
        builder = builder.add_extension(x509.KeyUsage(
            digital_signature=True, key_cert_sign=True, crl_sign=True, content_commitment=False,
            key_encipherment=False, data_encipherment=False, key_agreement=False,
            encipher_only=False, decipher_only=False), critical=True)
    else:
        builder = builder.add_extension(x509.ExtendedKeyUsage(
            [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
    cert = builder.sign(key if is_ca else ca_key, hashes.SHA256())
    return key, cert


def _pem_key(key) -> bytes:
    from cryptography.hazmat.primitives import serialization
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _pem_cert(cert) -> bytes:
    from cryptography.hazmat.primitives import serialization
    return cert.public_bytes(serialization.Encoding.PEM)


def _smime_sign(cert, key, data: bytes) -> bytes:
    """Detached S/MIME signature of ``data``, as DDS Security reads governance/permissions."""
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.serialization import pkcs7
    return (pkcs7.PKCS7SignatureBuilder().set_data(data).add_signer(cert, key, hashes.SHA256())
            .sign(serialization.Encoding.SMIME,
                  [pkcs7.PKCS7Options.Text, pkcs7.PKCS7Options.DetachedSignature]))


def governance_xml(domain_id: int) -> bytes:
    """SROS2's default governance: only authenticated participants, everything encrypted."""
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
    xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      <domains><id>{int(domain_id)}</id></domains>
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
      <rtps_protection_kind>SIGN</rtps_protection_kind>
      <topic_access_rules>
        <topic_rule>
          <topic_expression>*</topic_expression>
          <enable_discovery_protection>true</enable_discovery_protection>
          <enable_liveliness_protection>true</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>ENCRYPT</metadata_protection_kind>
          <data_protection_kind>ENCRYPT</data_protection_kind>
        </topic_rule>
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
""".encode()


def permissions_xml(enclave: str, domain_id: int, not_before: datetime.datetime,
                    not_after: datetime.datetime) -> bytes:
    """Permissions of one enclave: every topic of the run's domain (SROS2's default policy,
    ``/*`` for topics, services and actions, covers the same).
    """
    stamp = '%Y-%m-%dT%H:%M:%S'
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
    xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd">
  <permissions>
    <grant name="{enclave}">
      <subject_name>CN={enclave}</subject_name>
      <validity>
        <not_before>{not_before.strftime(stamp)}</not_before>
        <not_after>{not_after.strftime(stamp)}</not_after>
      </validity>
      <allow_rule>
        <domains><id>{int(domain_id)}</id></domains>
        <publish><topics><topic>*</topic></topics></publish>
        <subscribe><topics><topic>*</topic></topics></subscribe>
      </allow_rule>
      <default>DENY</default>
    </grant>
  </permissions>
</dds>
""".encode()


def enclave_name(name: str) -> str:
    """The SROS2 enclave of process ``name``: ``/uam/<name>``.

    Raises:
        ValueError: ``name`` is not a valid ROS name segment (letters, digits, underscores).
    """
    if not _NAME.match(name):
        raise ValueError(f'process name {name!r}: expected letters, digits and underscores, '
                         'starting with a letter (it names an SROS2 enclave)')
    return f'{ENCLAVE_ROOT}/{name}'


def make_keystore(keystore: pathlib.Path, names: list[str], domain_id: int) -> dict[str,
                                                                                     pathlib.Path]:
    """Create a keystore in the SROS2 layout with a fresh CA and one enclave per name.

    Args:
        keystore: directory to create (must not hold a keystore yet).
        names: process names; enclave ``/uam/<name>`` each.
        domain_id: DDS domain the governance and permissions are for.

    Returns:
        {name: enclave directory}.

    Raises:
        FileExistsError: ``keystore`` already has a CA (a run's keys are made once).
        ValueError: a name is not a valid enclave segment, or names repeat.
    """
    if len(set(names)) != len(names):
        raise ValueError(f'process names repeat: {names}')
    enclaves = {name: enclave_name(name) for name in names}
    public, private, enclaves_dir = (keystore / 'public', keystore / 'private',
                                     keystore / 'enclaves')
    if (public / 'ca.cert.pem').exists():
        raise FileExistsError(f'{keystore} already holds a keystore')
    for directory in (keystore, public, private, enclaves_dir):
        directory.mkdir(parents=True, exist_ok=True)
    keystore.chmod(0o700)
    private.chmod(0o700)
    now = datetime.datetime.now(datetime.UTC)
    ca_key, ca_cert = _key_and_cert(CA_COMMON_NAME, not_before=now)
    (public / 'ca.cert.pem').write_bytes(_pem_cert(ca_cert))
    _write_private(private / 'ca.key.pem', _pem_key(ca_key))
    for role in ('identity_ca', 'permissions_ca'):
        _link('ca.cert.pem', public / f'{role}.cert.pem')
        _link('ca.key.pem', private / f'{role}.key.pem')
    governance = governance_xml(domain_id)
    (enclaves_dir / 'governance.xml').write_bytes(governance)
    (enclaves_dir / 'governance.p7s').write_bytes(_smime_sign(ca_cert, ca_key, governance))
    dirs = {}
    for name, enclave in enclaves.items():
        enclave_dir = enclaves_dir / enclave.lstrip('/')
        enclave_dir.mkdir(parents=True, exist_ok=True)
        key, cert = _key_and_cert(enclave, ca_key, ca_cert, not_before=now)
        _write_private(enclave_dir / 'key.pem', _pem_key(key))
        (enclave_dir / 'cert.pem').write_bytes(_pem_cert(cert))
        for role in ('identity_ca', 'permissions_ca'):
            _link(os.path.relpath(public / f'{role}.cert.pem', enclave_dir),
                  enclave_dir / f'{role}.cert.pem')
        _link(os.path.relpath(enclaves_dir / 'governance.p7s', enclave_dir),
              enclave_dir / 'governance.p7s')
        permissions = permissions_xml(enclave, domain_id, now, now + CERT_VALIDITY)
        (enclave_dir / 'permissions.xml').write_bytes(permissions)
        (enclave_dir / 'permissions.p7s').write_bytes(_smime_sign(ca_cert, ca_key, permissions))
        dirs[name] = enclave_dir
    return dirs


# -- Fast DDS TLS profiles ----------------------------------------------------------------------
def find_config(name: str) -> pathlib.Path:
    """``config/dds/<name>`` (the TLS profile template, the OpenSSL configuration): of
    ``UAM_ROOT``, the working directory, or the source tree this module is in.

    Raises:
        FileNotFoundError: in none of them (the message lists where it looked).
    """
    roots = []
    if os.environ.get('UAM_ROOT'):
        roots.append(pathlib.Path(os.environ['UAM_ROOT']))
    roots += [pathlib.Path.cwd(), pathlib.Path(__file__).resolve().parents[3]]
    candidates = [root / CONFIG_DIR / name for root in roots]
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(f'{CONFIG_DIR}/{name} not found; looked at '
                            + ', '.join(map(str, candidates)))


def _child(parent: ET.Element, path: str) -> ET.Element:
    ns = {'f': _FASTDDS_NS}
    element = parent.find('/'.join(f'f:{part}' for part in path.split('/')), ns)
    if element is None:
        raise ValueError(f'Fast DDS profile template: no element {path!r}')
    return element


def tls_profile(template: pathlib.Path, enclave_dir: pathlib.Path, port: int,
                peer_ports: list[int], address: str = LOOPBACK) -> bytes:
    """One process's Fast DDS profile from the template: its certificate and key, the run's CA,
    its listening port and every peer's locator.

    Args:
        template: the profile template (config/dds/tls_participant.xml).
        enclave_dir: the process's enclave directory (cert.pem, key.pem, identity_ca.cert.pem).
        port: TCP port this process listens on.
        peer_ports: TCP ports of the processes this one connects to.
        address: IPv4 address every process of the run listens on.
    """
    ET.register_namespace('', _FASTDDS_NS)
    tree = ET.parse(template)
    profiles = _child(tree.getroot(), 'profiles')
    transport = _child(profiles, 'transport_descriptors/transport_descriptor')
    _child(transport, 'interfaceWhiteList/address').text = address
    _child(transport, 'listening_ports/port').text = str(int(port))
    tls = _child(transport, 'tls')
    _child(tls, 'cert_chain_file').text = str(enclave_dir / 'cert.pem')
    _child(tls, 'private_key_file').text = str(enclave_dir / 'key.pem')
    _child(tls, 'verify_file').text = str(enclave_dir / 'identity_ca.cert.pem')
    builtin = _child(profiles, 'participant/rtps/builtin')
    peers = _child(builtin, 'initialPeersList')
    peers.remove(_child(peers, 'locator'))
    if not peer_ports:
        # Fast DDS rejects an empty list, and then the whole profile: no builtin at all.
        _child(profiles, 'participant/rtps').remove(builtin)
    for peer_port in peer_ports:
        locator = ET.SubElement(peers, f'{{{_FASTDDS_NS}}}locator')
        tcp = ET.SubElement(locator, f'{{{_FASTDDS_NS}}}tcpv4')
        ET.SubElement(tcp, f'{{{_FASTDDS_NS}}}address').text = address
        ET.SubElement(tcp, f'{{{_FASTDDS_NS}}}physical_port').text = str(int(peer_port))
    ET.indent(tree, space='  ')
    return ET.tostring(tree.getroot(), encoding='utf-8', xml_declaration=True) + b'\n'


# Listening ports come from below the kernel's ephemeral range (32768-60999 by default, which
# also holds the domain reservations): an outgoing connection of any process - Fast DDS's own
# TCP clients included - takes its local port from that range and could take ours between our
# check and the participant's bind.
LISTEN_PORT_RANGE = (20000, 32768)


def free_tcp_ports(count: int, address: str = LOOPBACK) -> list[int]:
    """``count`` distinct TCP ports in ``LISTEN_PORT_RANGE`` free on ``address`` now.

    They are released before the processes bind them; a process that takes one in between
    makes that participant fail to listen (Fast DDS logs it), not join someone else's run.
    """
    chooser = random.SystemRandom()
    ports: list[int] = []
    for _attempt in range(1000):
        if len(ports) == count:
            break
        port = chooser.randrange(*LISTEN_PORT_RANGE)
        if port in ports:
            continue
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
            try:
                sock.bind((address, port))
            except OSError:
                continue
        ports.append(port)
    if len(ports) < count:
        raise RuntimeError(f'no {count} free TCP ports in {LISTEN_PORT_RANGE} on {address}')
    return ports


def prepare_secure_run(run_dir: str | os.PathLike, names: list[str], *,
                       backend: Backend | None = None, domain_id: int | None = None,
                       address: str = LOOPBACK) -> SecureRun:
    """Make the run's CA, a certificate per process and (TLS) a Fast DDS profile per process.

    Args:
        run_dir: the run directory; the keystore goes to ``keystore/``, the profiles and the
            port map to ``dds/``.
        names: every process of the run that joins DDS (e.g. recorder, guidance, avoid0, sim).
        backend: how to secure it (default :func:`detect_backend`).
        domain_id: the run's DDS domain (default ``ROS_DOMAIN_ID``, else 0); governance and
            permissions name it.
        address: IPv4 address the processes listen on and reach each other at.

    Returns:
        The prepared run; ``environment(name)`` gives each process's variables.

    Raises:
        SecurityUnavailable: this installation cannot secure a run (see :func:`detect_backend`).
        ValueError: a name is not a valid enclave segment, or names repeat.
    """
    backend = backend or detect_backend()
    if domain_id is None:
        domain_id = int(os.environ.get('ROS_DOMAIN_ID') or 0)
    run_dir = pathlib.Path(run_dir).resolve()
    keystore = run_dir / 'keystore'
    enclave_dirs = make_keystore(keystore, list(names), domain_id)
    participants = {}
    openssl_conf = None
    if backend.kind == SROS2:
        for name in names:
            participants[name] = Participant(name, enclave_name(name), enclave_dirs[name], 0,
                                             None)
    else:
        template = find_config(PROFILE_TEMPLATE)
        dds_dir = run_dir / 'dds'
        dds_dir.mkdir(parents=True, exist_ok=True)
        openssl_conf = dds_dir / OPENSSL_CONFIG
        openssl_conf.write_bytes(find_config(OPENSSL_CONFIG).read_bytes())
        ports = free_tcp_ports(len(names), address)
        for index, name in enumerate(names):
            # Each pair of processes is connected once, by the later one: Fast DDS 2.14 drops
            # both connections when two participants dial each other.
            profile = dds_dir / f'{name}.xml'
            profile.write_bytes(tls_profile(template, enclave_dirs[name], ports[index],
                                            ports[:index], address))
            participants[name] = Participant(name, enclave_name(name), enclave_dirs[name],
                                             ports[index], profile)
    secure = SecureRun(backend, keystore, participants, openssl_conf)
    secure.save(run_dir / 'dds' / 'secure_run.json', domain_id=domain_id, address=address)
    return secure


def load_secure_run(run_dir: str | os.PathLike) -> SecureRun:
    """The prepared run of ``run_dir`` (from its ``dds/secure_run.json``), e.g. to start one of
    its processes by hand.

    Raises:
        FileNotFoundError: ``run_dir`` was not prepared by :func:`prepare_secure_run`.
    """
    path = pathlib.Path(run_dir) / 'dds' / 'secure_run.json'
    data = json.loads(path.read_text())
    participants = {
        name: Participant(name, entry['enclave'], pathlib.Path(entry['enclave_dir']),
                          int(entry['port']),
                          pathlib.Path(entry['profile']) if entry['profile'] else None)
        for name, entry in data['participants'].items()}
    return SecureRun(Backend(data['backend'], data['detail']), pathlib.Path(data['keystore']),
                     participants,
                     pathlib.Path(data['openssl_conf']) if data['openssl_conf'] else None)


# -- for the launcher ----------------------------------------------------------------------------
SECURE_FLAG_HELP = ('secure the run: a per-run CA and a certificate per process; every process '
                    'joins only with it (SROS2 enclaves where DDS Security exists, else Fast DDS '
                    'TLS over TCP with mutual verification and no UDP/shared memory); refuses '
                    'where neither works')


def add_secure_argument(parser: argparse.ArgumentParser) -> None:
    """``--secure`` for ``uam run``."""
    parser.add_argument('--secure', action='store_true', help=SECURE_FLAG_HELP)


def main(argv: list[str] | None = None) -> int:
    """``python -m uam_tools.security``: how this installation would secure a run, or start a
    command as one process of a prepared run.
    """
    parser = argparse.ArgumentParser(prog='python -m uam_tools.security',
                                     description='Transport security of `uam run --secure`.')
    commands = parser.add_subparsers(dest='command')
    commands.add_parser('check', help='say how a run would be secured here (exit 0), or why it '
                                      'cannot be (exit 2)')
    run = commands.add_parser('exec', help='run a command as process NAME of a prepared run '
                                           '(its certificate, profile and port)')
    run.add_argument('run_dir', help='the run directory (holds dds/secure_run.json)')
    run.add_argument('name', help='process name, e.g. sim')
    run.add_argument('argv', nargs=argparse.REMAINDER, help='the command and its arguments')
    args = parser.parse_args(argv)
    if args.command == 'exec':
        secure = load_secure_run(args.run_dir)
        if args.name not in secure.participants:
            print(f'{args.run_dir} has no process {args.name!r}; it has: '
                  f'{", ".join(secure.participants)}', file=sys.stderr)
            return 2
        command = args.argv[1:] if args.argv[:1] == ['--'] else args.argv
        if not command:
            parser.error('exec: no command given')
        os.execvpe(command[0], command, dict(os.environ, **secure.environment(args.name)))
    try:
        backend = detect_backend()
    except SecurityUnavailable as exc:
        print(f'uam run --secure is not available here: {exc}', file=sys.stderr)
        return 2
    print(f'{backend.kind}: {backend.detail}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
