//! Simulator worker: hosts sessions, runs control loops, streams steps to the archiver.
