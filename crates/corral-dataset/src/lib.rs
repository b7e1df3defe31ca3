//! The corral MCAP dataset format: writer, reader, info.
