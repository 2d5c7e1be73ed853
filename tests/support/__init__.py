"""Helpers shared by the tests: processes (ports, children, stopping) and the SITL with a client."""
