"""The MPC problem declared once: its declarations, their definition and transcription."""
