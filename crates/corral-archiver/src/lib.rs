//! Archiver: receives episodes and commits them to the dataset.
