"""The node processes of an episode through ROS: a ROS domain of its own, the executables
where `ros2 run` finds them, and starting and stopping them as a user would."""
from __future__ import annotations

import contextlib
import os
import signal
import subprocess

from cylarm_common.prefix import include_own_prefix


@contextlib.contextmanager
def private_domain(domain_id: int | None = None):
    """Run in ROS domain `domain_id`, or in one no other run on this machine holds.

    The episode's nodes then cannot hear, or be heard by, anything else on the machine (a
    robot on domain 0, a second demo): both would corrupt a lock-step episode. Sets
    ROS_DOMAIN_ID for this process and the node processes it starts,
    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless it is set already (so discovery stays on
    this machine), and on Fast DDS without a profile file of the user's the discovery profile
    of config/fastdds_discovery.xml (the nodes find this process within 0.1 s instead of up to
    3 s); yields the id.
    """
    old = os.environ.get('ROS_DOMAIN_ID')
    local = 'ROS_AUTOMATIC_DISCOVERY_RANGE' not in os.environ
    if local:
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    profile = PROFILE_VARIABLE if uses_default_fastdds_profile() else None
    if profile is not None:
        os.environ[profile] = share_file('cylarm_tuner', 'config', 'fastdds_discovery.xml')
    held = None
    try:
        if domain_id is None:
            # Entered and left by hand, so an exception of the run never goes into the
            # coordinator's generator: it catches OSError around its yield to try the next
            # domain, and a TimeoutError (an OSError) thrown in there made it yield again.
            from domain_coordinator import domain_id as free_domain
            held = free_domain()
            domain_id = held.__enter__()
        os.environ['ROS_DOMAIN_ID'] = str(domain_id)
        yield domain_id
    finally:
        if held is not None:
            held.__exit__(None, None, None)
        if local:
            os.environ.pop('ROS_AUTOMATIC_DISCOVERY_RANGE', None)
        if profile is not None:
            os.environ.pop(profile, None)
        if old is None:
            os.environ.pop('ROS_DOMAIN_ID', None)
        else:
            os.environ['ROS_DOMAIN_ID'] = old


#: Fast DDS reads its default profile file from this variable (FASTDDS_DEFAULT_PROFILES_FILE
#: is the newer name of the same setting).
PROFILE_VARIABLE = 'FASTRTPS_DEFAULT_PROFILES_FILE'


def uses_default_fastdds_profile(environ=os.environ) -> bool:
    """True if the ROS middleware is Fast DDS (the default) and no profile file is set."""
    rmw = environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp') or 'rmw_fastrtps_cpp'
    return (rmw.startswith('rmw_fastrtps') and not environ.get(PROFILE_VARIABLE)
            and not environ.get('FASTDDS_DEFAULT_PROFILES_FILE'))


def executable(package: str, name: str) -> str:
    """<prefix>/lib/<package>/<name>, the path `ros2 run package name` executes."""
    from ament_index_python.packages import get_package_prefix
    include_own_prefix()
    path = os.path.join(get_package_prefix(package), 'lib', package, name)
    if not os.access(path, os.X_OK):
        raise FileNotFoundError(f'{path} is missing or not executable')
    return path


def share_file(package: str, *parts: str) -> str:
    from ament_index_python.packages import get_package_share_directory
    include_own_prefix()
    return os.path.join(get_package_share_directory(package), *parts)


def _orphan_guard():
    """In the child before exec: die with the parent (Linux), so a killed main job leaves no
    node behind."""
    try:
        import ctypes
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def start_process(cmd, log):
    """A node process: its output to `log` (a file, or None for this process's stderr);
    SIGTERM when this process dies."""
    return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT if log else None,
                            stdin=subprocess.DEVNULL, preexec_fn=_orphan_guard)


def stop_processes(procs):
    """SIGINT (as Ctrl-C would), then wait; kill what does not stop within 5 s."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in procs:
        try:
            p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def node_logs(log_dir: str, variant: str) -> dict:
    """Where each node of a variant's episode writes its output."""
    return {n: os.path.join(log_dir, f'{variant}.{n}.log') for n in ('controller', 'sim')}
