//! Test support: free ports, timeouts, wiring sessions together.
