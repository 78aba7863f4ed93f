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
    robot on domain 0, a second demo): both would corrupt a lock-step episode. Sets, for this
    process and the node processes it starts, ROS_DOMAIN_ID; ROS_AUTOMATIC_DISCOVERY_RANGE=
    LOCALHOST unless it is set already (so discovery stays on this machine); and on Fast DDS,
    unless the user set a profile file, the discovery profile config/fastdds_discovery.xml
    (the nodes find this process within 0.1 s instead of up to 3 s). Puts every variable back
    on the way out; yields the id.
    """
    saved = {name: os.environ.get(name)
             for name in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', *PROFILE_VARIABLES)}
    held = None
    try:
        os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        use_discovery_profile()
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
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


#: Where Fast DDS looks for a profile file: 2.x (ROS 2 Jazzy) reads the first, 3.x the second.
PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')


def uses_default_fastdds_profile(environ=os.environ) -> bool:
    """True if the ROS middleware is Fast DDS (the default) and no profile file is set."""
    rmw = environ.get('RMW_IMPLEMENTATION') or 'rmw_fastrtps_cpp'
    return rmw.startswith('rmw_fastrtps') and not any(environ.get(v) for v in PROFILE_VARIABLES)


def use_discovery_profile(environ=os.environ) -> None:
    """Point Fast DDS's profile variables at config/fastdds_discovery.xml, on Fast DDS with no
    profile file of the user's and the file installed; otherwise change nothing."""
    profile = discovery_profile() if uses_default_fastdds_profile(environ) else None
    for name in PROFILE_VARIABLES if profile is not None else ():
        environ[name] = profile


def discovery_profile() -> str | None:
    """The installed config/fastdds_discovery.xml of cylarm_tuner, or None if it is missing."""
    try:
        path = share_file('cylarm_tuner', 'config', 'fastdds_discovery.xml')
    except LookupError:   # cylarm_tuner not in the ament index
        return None
    return path if os.path.isfile(path) else None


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
