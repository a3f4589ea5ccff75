"""Adapters to external protocols: MAVLink, MAVSDK, Zenoh."""
