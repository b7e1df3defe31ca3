//! Integration tests of corral-bc: learning from expert data (and not from random actions),
//! the policy file, selection and augmentation, the classifier head, and the comparison.

// clippy's allow-unwrap-in-tests covers `#[test]` functions only, not the helpers they share.
#![allow(clippy::unwrap_used)]

mod support;

mod compare;
mod learning;
mod policy_file;
mod selection;
