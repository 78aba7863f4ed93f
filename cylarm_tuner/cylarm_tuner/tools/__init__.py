"""Tools for a running ROS graph that need nothing of the tuner: `param_cli` (`ros2 param` for
machines without ROS tools, with `param_verbs` and `param_session`) and `record` (MCAP bags of
live topics, with `recorder`). Their executables are `ros2 run cylarm_tuner param|record` and
`./cylarm param`; the tuner's closed loop records its bags through `recorder`.
"""
