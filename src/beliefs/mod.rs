//! Layer 5, beliefs and their inference: the JLP factor and belief (6.49)–(6.51),
//! the hybrid belief of WEU and MH (6.15)–(6.28), inference over a
//! measurement log, and the sequential λ belief of one object (Ch. 5, (5.7)–(5.14)). May use `math`, `graph`, `models` and `io`.

pub mod da;
pub mod distributed;
pub mod hybrid;
pub mod infer;
pub mod jlp;
pub mod pruning;
pub mod report;
pub mod semantic;
pub mod sequential;
