//! `kneesim import` of the embedded knee: decode, mesh every structure, write the model.
//! Target (foundation issue): under 3 s wall in release on a 2-core machine.

use criterion::{Criterion, criterion_group, criterion_main};
use kneesim::import::{self, EMBEDDED_NAME, ImportOptions};
use std::time::Duration;

fn import_embedded(c: &mut Criterion) {
    let mut group = c.benchmark_group("import");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(30));
    group.bench_function("decode_embedded_nrrd", |b| {
        b.iter(|| import::embedded_volume().unwrap())
    });
    let volume = import::embedded_volume().unwrap();
    group.bench_function("build_model_embedded", |b| {
        b.iter(|| {
            import::build_model(
                &volume,
                EMBEDDED_NAME,
                &ImportOptions::default(),
                &|_, _| {},
            )
            .unwrap()
        })
    });
    let dir = tempfile::tempdir().unwrap();
    group.bench_function("import_embedded_to_disk", |b| {
        b.iter(|| {
            let volume = import::embedded_volume().unwrap();
            let (model, _) = import::build_model(
                &volume,
                EMBEDDED_NAME,
                &ImportOptions::default(),
                &|_, _| {},
            )
            .unwrap();
            model.save(&dir.path().join("model")).unwrap();
        })
    });
    group.finish();
}

criterion_group!(benches, import_embedded);
criterion_main!(benches);
