//! Packet → points decoding (filled in with the LiDAR decoders).
use criterion::{Criterion, criterion_group, criterion_main};

fn decode(_c: &mut Criterion) {}

criterion_group!(benches, decode);
criterion_main!(benches);
