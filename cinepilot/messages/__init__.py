"""Versioned JSON message schemas exchanged over Zenoh (lens state and lens commands)."""
