"""``uam run --secure``: the keystore, the TLS profiles, the back-end choice, and real processes
that talk when secured while participants without the run's certificate neither see nor command.
"""

import json
import os
import pathlib
import shutil
import signal
import stat
import subprocess
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from uam_tools import dds_profile, security
from uam_tools.executables import executable_path

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCENARIO = ROOT / 'config' / 'scenarios' / 'default.yaml'
XSD = 'share/fastRTPS_profiles.xsd'
NS = {'f': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}


def fastdds_xsd():
    """Fast DDS's own profile schema, shipped with the installation (None if not found)."""
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix and (pathlib.Path(prefix) / XSD).is_file():
            return pathlib.Path(prefix) / XSD
    return None


# -- keystore ------------------------------------------------------------------------------------
def test_keystore_has_the_sros2_layout_and_a_ca_signed_certificate_per_enclave(tmp_path):
    from cryptography import x509
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    keystore = tmp_path / 'keystore'
    dirs = security.make_keystore(keystore, ['sim', 'avoid0'], domain_id=7)
    assert dirs == {'sim': keystore / 'enclaves/uam/sim',
                    'avoid0': keystore / 'enclaves/uam/avoid0'}
    for name in ('public/ca.cert.pem', 'public/identity_ca.cert.pem',
                 'public/permissions_ca.cert.pem', 'private/ca.key.pem',
                 'private/identity_ca.key.pem', 'private/permissions_ca.key.pem',
                 'enclaves/governance.xml', 'enclaves/governance.p7s'):
        assert (keystore / name).is_file(), name
    ca = x509.load_pem_x509_certificate((keystore / 'public/ca.cert.pem').read_bytes())
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    for name, enclave_dir in dirs.items():
        for file in ('cert.pem', 'key.pem', 'identity_ca.cert.pem', 'permissions_ca.cert.pem',
                     'governance.p7s', 'permissions.xml', 'permissions.p7s'):
            assert (enclave_dir / file).is_file(), (name, file)
        cert = x509.load_pem_x509_certificate((enclave_dir / 'cert.pem').read_bytes())
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == f'/uam/{name}'
        assert cert.issuer == ca.subject
        cert.verify_directly_issued_by(ca)
        usage = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
        assert {ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH} <= set(usage)
        assert isinstance(cert.public_key().curve, ec.SECP256R1)
        assert stat.S_IMODE((enclave_dir / 'key.pem').stat().st_mode) == 0o600
        permissions = ET.fromstring((enclave_dir / 'permissions.xml').read_bytes())
        assert permissions.find('permissions/grant/subject_name').text == f'CN=/uam/{name}'
        assert permissions.find('permissions/grant/allow_rule/domains/id').text == '7'
    assert stat.S_IMODE((keystore / 'private').stat().st_mode) == 0o700
    with pytest.raises(FileExistsError):
        security.make_keystore(keystore, ['sim'], domain_id=7)


@pytest.mark.skipif(shutil.which('openssl') is None, reason='needs the openssl command')
def test_governance_and_permissions_are_smime_signed_by_the_ca(tmp_path):
    keystore = tmp_path / 'keystore'
    security.make_keystore(keystore, ['sim'], domain_id=3)
    ca = keystore / 'public/permissions_ca.cert.pem'
    enclave = 'enclaves/uam/sim'
    for signed, plain in (('enclaves/governance.p7s', 'enclaves/governance.xml'),
                          (f'{enclave}/permissions.p7s', f'{enclave}/permissions.xml')):
        done = subprocess.run(['openssl', 'smime', '-verify', '-in', str(keystore / signed),
                               '-CAfile', str(ca), '-text'], capture_output=True, timeout=30)
        assert done.returncode == 0, done.stderr.decode()
        assert done.stdout.replace(b'\r\n', b'\n') == (keystore / plain).read_bytes()
    # Signed by another CA, the same file does not verify against this one.
    other = tmp_path / 'other'
    security.make_keystore(other, ['sim'], domain_id=3)
    done = subprocess.run(['openssl', 'smime', '-verify', '-in',
                           str(other / 'enclaves/governance.p7s'), '-CAfile', str(ca)],
                          capture_output=True, timeout=30)
    assert done.returncode != 0


@pytest.mark.parametrize('names', [['sim', 'sim'], ['9lives'], ['a/b'], ['']])
def test_bad_process_names_are_refused(tmp_path, names):
    with pytest.raises(ValueError):
        security.make_keystore(tmp_path / 'keystore', names, domain_id=0)


# -- profiles and environment -------------------------------------------------------------------
TLS_BACKEND = security.Backend(security.TLS, 'test')


def test_each_process_gets_a_tls_only_profile_and_dials_the_earlier_ones(tmp_path):
    names = ['recorder', 'guidance', 'avoid0', 'sim']
    secure = security.prepare_secure_run(tmp_path, names, backend=TLS_BACKEND, domain_id=5)
    ports = [secure.participants[n].port for n in names]
    assert len(set(ports)) == len(ports)
    for index, name in enumerate(names):
        participant = secure.participants[name]
        root = ET.parse(participant.profile).getroot()
        transport = root.find('f:profiles/f:transport_descriptors/f:transport_descriptor', NS)
        assert transport.find('f:type', NS).text == 'TCPv4'
        assert transport.find('f:listening_ports/f:port', NS).text == str(ports[index])
        tls = transport.find('f:tls', NS)
        assert tls.find('f:cert_chain_file', NS).text == str(participant.enclave_dir / 'cert.pem')
        assert tls.find('f:private_key_file', NS).text == str(participant.enclave_dir / 'key.pem')
        assert tls.find('f:verify_file', NS).text == str(
            participant.enclave_dir / 'identity_ca.cert.pem')
        assert [v.text for v in tls.findall('f:verify_mode/f:verify', NS)] == [
            'VERIFY_PEER', 'VERIFY_FAIL_IF_NO_PEER_CERT']
        rtps = root.find('f:profiles/f:participant/f:rtps', NS)
        assert rtps.find('f:useBuiltinTransports', NS).text == 'false'
        peers = [int(p.text) for p in rtps.findall(
            'f:builtin/f:initialPeersList/f:locator/f:tcpv4/f:physical_port', NS)]
        assert peers == ports[:index]
    described = json.loads((tmp_path / 'dds' / 'secure_run.json').read_text())
    assert described['participants']['sim']['port'] == ports[-1]
    assert security.load_secure_run(tmp_path) == secure


@pytest.mark.skipif(shutil.which('xmllint') is None or fastdds_xsd() is None,
                    reason='needs xmllint and the Fast DDS profile schema')
def test_template_and_generated_profiles_are_valid_against_the_fastdds_schema(tmp_path):
    secure = security.prepare_secure_run(tmp_path, ['a', 'b'], backend=TLS_BACKEND)
    files = [security.find_config(security.PROFILE_TEMPLATE),
             security.find_config(dds_profile.TEMPLATE),
             dds_profile.write_profile(tmp_path / 'shm.xml', 10_000)] + [
        p.profile for p in secure.participants.values()]
    done = subprocess.run(['xmllint', '--noout', '--schema', str(fastdds_xsd()),
                           *map(str, files)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr


def test_tls_environment_points_fastdds_and_openssl_at_the_run(tmp_path):
    secure = security.prepare_secure_run(tmp_path, ['sim', 'avoid0'], backend=TLS_BACKEND)
    env = secure.environment('sim')
    assert env['FASTRTPS_DEFAULT_PROFILES_FILE'] == str(secure.participants['sim'].profile)
    assert env['RMW_IMPLEMENTATION'] == 'rmw_fastrtps_cpp'
    assert env['ROS_SECURITY_ENABLE'] == 'false'
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SUBNET'
    assert 'VerifyMode = Peer,Require' in pathlib.Path(env['OPENSSL_CONF']).read_text()
    assert secure.environment('avoid0')['FASTRTPS_DEFAULT_PROFILES_FILE'] != env[
        'FASTRTPS_DEFAULT_PROFILES_FILE']
    with pytest.raises(KeyError):
        secure.environment('intruder')


def test_sros2_environment_names_keystore_and_enclave(tmp_path):
    # Composition only: no DDS Security here to run it against (docs/security.md says so).
    secure = security.prepare_secure_run(tmp_path, ['sim'], domain_id=4,
                                         backend=security.Backend(security.SROS2, 'test'))
    env = secure.environment('sim')
    assert env['ROS_SECURITY_ENABLE'] == 'true'
    assert env['ROS_SECURITY_STRATEGY'] == 'Enforce'
    assert env['ROS_SECURITY_KEYSTORE'] == str(tmp_path.resolve() / 'keystore')
    assert env['ROS_SECURITY_ENCLAVE_OVERRIDE'] == '/uam/sim'
    assert (pathlib.Path(env['ROS_SECURITY_KEYSTORE']) / 'enclaves/uam/sim/cert.pem').is_file()
    assert 'FASTRTPS_DEFAULT_PROFILES_FILE' not in env
    assert not (tmp_path / 'dds' / 'sim.xml').exists()


# -- which back end -----------------------------------------------------------------------------
def fake_libraries(directory, fastrtps=b'', rmw=b''):
    directory.mkdir(parents=True, exist_ok=True)
    (directory / 'libfastrtps.so.2.14.5').write_bytes(b'\x7fELF' + fastrtps)
    (directory / 'librmw_fastrtps_shared_cpp.so').write_bytes(b'\x7fELF' + rmw)
    return [directory]


def test_backend_follows_what_the_libraries_contain(tmp_path):
    tls = b' VERIFY_FAIL_IF_NO_PEER_CERT SSL_CTX_new '
    jazzy = {'ROS_DISTRO': 'jazzy'}
    dirs = fake_libraries(tmp_path / 'tls', tls, b"doesn't have the security libraries")
    assert security.detect_backend(jazzy, dirs).kind == security.TLS
    dirs = fake_libraries(tmp_path / 'sros2', tls + b'builtin.PKI-DH', b'enclave')
    assert security.detect_backend(jazzy, dirs).kind == security.SROS2
    assert security.detect_backend({'ROS_DISTRO': 'humble'}, dirs).kind == security.TLS
    dirs = fake_libraries(tmp_path / 'none', b'UDPv4', b'')
    with pytest.raises(security.SecurityUnavailable, match='neither the DDS Security plugins'):
        security.detect_backend(jazzy, dirs)
    with pytest.raises(security.SecurityUnavailable, match='no Fast DDS library'):
        security.detect_backend(jazzy, [tmp_path / 'empty'])


def test_this_installation_has_a_backend_and_the_cli_says_which():
    backend = security.detect_backend()
    done = subprocess.run([sys.executable, '-m', 'uam_tools.security', 'check'],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith(f'{backend.kind}: ')


def test_cli_refuses_clearly_where_nothing_can_secure_a_run(tmp_path):
    fake_libraries(tmp_path / 'lib', b'UDPv4', b'')
    env = dict(os.environ, AMENT_PREFIX_PATH=str(tmp_path), LD_LIBRARY_PATH='')
    done = subprocess.run([sys.executable, '-m', 'uam_tools.security', 'check'], env=env,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert 'not available here' in done.stderr and 'libfastrtps' in done.stderr


# -- real processes -----------------------------------------------------------------------------
needs_tls = pytest.mark.skipif(
    security.detect_backend().kind != security.TLS,
    reason='the TLS back end is what these wheels have; a DDS Security install uses SROS2')


def smoke(executable, env, *args):
    return subprocess.Popen([executable_path('uam_tools', executable), *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def finish(proc, timeout_s=90):
    try:
        out, _ = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return proc.returncode, out


def stop(proc):
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    return finish(proc, 15)


def intruder_profile(path, ports, tls=None):
    """A participant that knows every port of the run: plain TCP (tls None), TLS presenting no
    certificate (tls 'none'), or TLS with a certificate of its own CA (tls (cert, key)); it
    verifies nothing itself.
    """
    if tls is None:
        tls_xml = ''
    elif tls == 'none':
        tls_xml = '<tls><verify_mode><verify>VERIFY_NONE</verify></verify_mode></tls>'
    else:
        tls_xml = (f'<tls><cert_chain_file>{tls[0]}</cert_chain_file><private_key_file>'
                   f'{tls[1]}</private_key_file><verify_mode><verify>VERIFY_NONE</verify>'
                   '</verify_mode></tls>')
    peers = ''.join(f'<locator><tcpv4><address>127.0.0.1</address><physical_port>{port}'
                    '</physical_port></tcpv4></locator>' for port in ports)
    path.write_text(f"""<?xml version="1.0" encoding="UTF-8" ?>
<dds xmlns="{NS['f']}"><profiles>
  <transport_descriptors><transport_descriptor>
    <transport_id>intruder</transport_id><type>TCPv4</type>{tls_xml}
  </transport_descriptor></transport_descriptors>
  <participant profile_name="intruder" is_default_profile="true"><rtps>
    <builtin><initialPeersList>{peers}</initialPeersList></builtin>
    <userTransports><transport_id>intruder</transport_id></userTransports>
    <useBuiltinTransports>false</useBuiltinTransports>
  </rtps></participant>
</profiles></dds>
""")
    return path


def intruder_envs(tmp_path, ros_env, ports):
    """Every kind of participant without this run's certificate, on the run's domain."""
    foreign = security.make_keystore(tmp_path / 'foreign', ['intruder'], domain_id=0)['intruder']
    kinds = {'udp_shm_default': None, 'tcp_plain': intruder_profile(tmp_path / 'tcp.xml', ports),
             'tls_no_cert': intruder_profile(tmp_path / 'nocert.xml', ports, 'none'),
             'tls_foreign_ca': intruder_profile(tmp_path / 'foreign.xml', ports,
                                                (foreign / 'cert.pem', foreign / 'key.pem'))}
    envs = {}
    for kind, profile in kinds.items():
        env = dict(ros_env)
        if profile is not None:
            env.update(FASTRTPS_DEFAULT_PROFILES_FILE=str(profile),
                       ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET')
        envs[kind] = env
    return envs


def secured(tmp_path, ros_env, names):
    secure = security.prepare_secure_run(tmp_path / 'run', names,
                                         domain_id=int(ros_env['ROS_DOMAIN_ID']))
    return secure, {n: dict(ros_env, **secure.environment(n)) for n in names}


@pytest.mark.system
@needs_tls
def test_secured_processes_talk_and_no_intruder_sees_the_traffic(tmp_path, ros_env):
    names = ['listener', 'talker', 'listener_late']
    secure, envs = secured(tmp_path, ros_env, names)
    ports = [p.port for p in secure.participants.values()]
    talker = smoke('smoke_talker', envs['talker'], '--aircraft', '20', '--period', '0.1')
    try:
        listeners = [smoke('smoke_listener', envs[n], '--count', '5', '--timeout', '45')
                     for n in ('listener', 'listener_late')]
        intruders = {kind: smoke('smoke_listener', env, '--count', '1', '--timeout', '12')
                     for kind, env in intruder_envs(tmp_path, ros_env, ports).items()}
        results = [finish(p) for p in listeners]
        seen = {kind: finish(p) for kind, p in intruders.items()}
    finally:
        stop(talker)
    for code, out in results:
        assert code == 0, out
        assert out.count('20 aircraft ok') == 5
    for kind, (code, out) in seen.items():
        assert code == 1 and 'timed out' in out and 'aircraft ok' not in out, (kind, out)


@pytest.mark.system
@needs_tls
def test_no_intruder_reaches_a_secured_subscriber(tmp_path, ros_env):
    secure, envs = secured(tmp_path, ros_env, ['listener'])
    port = secure.participants['listener'].port
    listener = smoke('smoke_listener', envs['listener'], '--count', '1', '--timeout', '12')
    talkers = [smoke('smoke_talker', env, '--aircraft', '5', '--period', '0.1')
               for env in intruder_envs(tmp_path, ros_env, [port]).values()]
    try:
        code, out = finish(listener)
    finally:
        for talker in talkers:
            stop(talker)
    assert code == 1 and 'timed out' in out and 'aircraft ok' not in out, out


@pytest.mark.system
@needs_tls
def test_without_the_openssl_configuration_fastdds_admits_a_client_without_certificate(
        tmp_path, ros_env):
    """Why OPENSSL_CONF is part of the environment: Fast DDS 2.14's accepting side does not ask
    for a client certificate by itself. The same run, minus that one variable, lets in the
    intruder the tests above keep out (so they do not pass for another reason).
    """
    secure, envs = secured(tmp_path, ros_env, ['talker'])
    del envs['talker']['OPENSSL_CONF']
    intruder_env = intruder_envs(tmp_path, ros_env, [secure.participants['talker'].port])
    talker = smoke('smoke_talker', envs['talker'], '--aircraft', '5', '--period', '0.1')
    try:
        code, out = finish(smoke('smoke_listener', intruder_env['tls_no_cert'], '--count', '2',
                                 '--timeout', '45'))
    finally:
        stop(talker)
    assert code == 0, out


@pytest.mark.system
@needs_tls
def test_plain_tcp_intruder_profile_works_against_a_plain_tcp_talker(tmp_path, ros_env):
    """The intruders' TCP set-up itself is sound: without TLS on the other end it connects."""
    secure, _envs = secured(tmp_path, ros_env, ['talker'])
    profile = ET.parse(secure.participants['talker'].profile)
    transport = profile.getroot().find('f:profiles/f:transport_descriptors/'
                                       'f:transport_descriptor', NS)
    transport.remove(transport.find('f:tls', NS))
    plain = tmp_path / 'plain_talker.xml'
    profile.write(plain)
    talker_env = dict(ros_env, FASTRTPS_DEFAULT_PROFILES_FILE=str(plain),
                      ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET')
    intruder_env = intruder_envs(tmp_path, ros_env, [secure.participants['talker'].port])
    talker = smoke('smoke_talker', talker_env, '--aircraft', '5', '--period', '0.1')
    try:
        code, out = finish(smoke('smoke_listener', intruder_env['tcp_plain'], '--count', '2',
                                 '--timeout', '45'))
    finally:
        stop(talker)
    assert code == 0, out


# -- the whole system, with an attacker ---------------------------------------------------------
ATTACK_DURATION_S = 200.0     # long enough for the intruder to match the run's endpoints


def system_run(tmp_path, env, secure, name):
    sys.path.insert(0, str(ROOT / 'bench'))
    from benchmarks._secure_system import run_system
    return run_system(SCENARIO, tmp_path / name, env, secure, hosts=2, record=False,
                      timeout_s=400, extra_args=('--duration', str(ATTACK_DURATION_S)))


def start_intruder(env, report):
    """The intruder, once it is up (its node made): a lock-step run is over in seconds, and an
    intruder still importing rclpy when it ends sees nothing.
    """
    proc = subprocess.Popen([sys.executable, str(ROOT / 'test' / 'intruder.py'), '--report',
                             str(report), '--timeout', '600', '--host-count', '2'], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    first = proc.stdout.readline()
    assert 'intruder: ready' in first, first + (proc.stdout.read() if proc.poll() else '')
    return proc


def trajectories(run_dir):
    series = np.load(run_dir / 'timeseries.npz')
    order = np.lexsort((series['traj_id'], series['traj_step']))
    return series['traj_id'][order], np.asarray(series['traj_pos'])[order]


@pytest.mark.system
@needs_tls
def test_an_attacker_commands_a_plain_run_but_not_a_secured_one(tmp_path, ros_env):
    from uam_sim import batch
    reference = batch.run(str(SCENARIO), out_dir=None, duration_s=ATTACK_DURATION_S,
                          progress=False)
    ref_ids, ref_pos = (reference.timeseries['traj_id'], reference.timeseries['traj_pos'])
    order = np.lexsort((ref_ids, reference.timeseries['traj_step']))
    ref_ids, ref_pos = ref_ids[order], np.asarray(ref_pos)[order]
    outcomes = {}
    for secure in (False, True):
        name = 'secured' if secure else 'plain'
        report = tmp_path / f'intruder-{name}.json'
        intruder = start_intruder(dict(ros_env, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST'),
                                  report)
        try:
            outcome, codes, summary = system_run(tmp_path, ros_env, secure, name)
        finally:
            stop(intruder)
        assert outcome == 'done' and codes['sim'] == 0, (name, outcome, codes)
        outcomes[name] = (json.loads(report.read_text()), summary, tmp_path / name)
    seen, _summary, run_dir = outcomes['plain']
    assert seen['traffic_seen'] > 10 and seen['commands_sent'] > 10
    ids, pos = trajectories(run_dir)
    assert not (np.array_equal(ids, ref_ids) and np.allclose(pos, ref_pos, atol=1e-6)), \
        "the attacker's commands did not change the plain run"
    seen, summary, run_dir = outcomes['secured']
    assert seen == {'traffic_seen': 0, 'commands_sent': 0}
    assert summary['deadline_misses'] == 0
    ids, pos = trajectories(run_dir)
    np.testing.assert_array_equal(ids, ref_ids)
    np.testing.assert_allclose(pos, ref_pos, rtol=0, atol=1e-6)
