//! Forward-backward, one EM iteration, forward only and decoding (Viterbi,
//! posterior) on the paper's workload:
//! 500 sequences x 13 frames x 5 features, K = 4, 16, 64, 128,
//! on one thread and on all threads.

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use hmm_core::{BernoulliHmm, FitConfig, Par, Sequence, em_step, random_model};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn workload() -> Vec<Sequence> {
    let truth = random_model(12, 5, 42, 0, 0.0).expect("valid sizes");
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    (0..500).map(|_| truth.sample(13, &mut rng).observations).collect()
}

fn pars() -> [(&'static str, Par); 2] {
    [("1-thread", Par::Seq), ("all-threads", Par::rayon(0))]
}

fn bench(c: &mut Criterion) {
    let data = workload();
    let models: Vec<(usize, BernoulliHmm)> =
        [4, 16, 64, 128].iter().map(|&k| (k, random_model(k, 5, 7, 0, 1e-6).expect("valid sizes"))).collect();
    let mut g = c.benchmark_group("em_iteration");
    for (k, m) in &models {
        for (name, par) in pars() {
            let cfg = FitConfig::new(*k).with_parallelism(par);
            g.bench_with_input(BenchmarkId::new(name, k), m, |b, m| b.iter(|| em_step(m, &data, &cfg).expect("fits")));
        }
    }
    g.finish();
    let mut g = c.benchmark_group("forward_backward");
    for (k, m) in &models {
        for (name, par) in pars() {
            g.bench_with_input(BenchmarkId::new(name, k), m, |b, m| b.iter(|| m.posteriors(&data, par).expect("ok")));
        }
    }
    g.finish();
    let mut g = c.benchmark_group("log_likelihood");
    for (k, m) in &models {
        g.bench_with_input(BenchmarkId::new("1-thread", k), m, |b, m| {
            b.iter(|| m.log_likelihoods(&data, Par::Seq).expect("ok"))
        });
    }
    g.finish();
    let mut g = c.benchmark_group("decode");
    for (k, m) in &models {
        g.bench_with_input(BenchmarkId::new("viterbi/1-thread", k), m, |b, m| {
            b.iter(|| m.viterbi_paths(&data, Par::Seq).expect("ok"))
        });
        g.bench_with_input(BenchmarkId::new("posterior/1-thread", k), m, |b, m| {
            b.iter(|| m.posterior_decodes(&data, Par::Seq).expect("ok"))
        });
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(3)).warm_up_time(std::time::Duration::from_secs(1));
    targets = bench
}
criterion_main!(benches);
