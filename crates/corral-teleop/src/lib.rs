//! Teleop clients: scripted bots and people-facing clients.
