//! Layer 5, beliefs and their inference: the JLP factor and belief (6.49)–(6.51),
//! the hybrid belief of WEU and MH (6.15)–(6.28), and inference over a
//! measurement log. May use `math`, `graph`, `models` and `io`.

pub mod hybrid;
pub mod infer;
pub mod jlp;
pub mod report;
