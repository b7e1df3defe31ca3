//! The Zenoh bus: sessions, key expressions, typed publish/subscribe/query and liveliness.
