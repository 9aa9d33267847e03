"""Zenoh authentication and access control for a Valet system (README.md here says how to turn them on).

``acl``: the router's access-control rules, built from deploy/graph.toml; ``keystore``: the role credentials
and the router's and services' Zenoh settings; ``cli``: ``valet security keystore|acl``; ``make_certs.sh``:
the certificates for TLS.
"""
