"""The bus and the services behind it: the zenoh lock-step protocol and the master's side of it
(:mod:`.lockstep`), the host that steps a service behind the bus (:mod:`.service_host`), TLS,
authentication and access control off loopback (:mod:`.security`), JSON key links for hardware
adapters and gateways (:mod:`.device_link`), message checks and command limits (:mod:`.safety`).
"""
