//! Coordinator: operator joins, assignment, sessions.
