//! Looking at a live stack from any machine on its Zenoh network.

pub mod echo;
pub mod hz;
pub mod live;
pub mod topics;
pub mod view;
