"""What both cylarm nodes share: the arm model (Eq. 1-4) and its compiled kernels, the
parameter-spec machinery, node start-up and the interface constants (topics, QoS, joints)."""
