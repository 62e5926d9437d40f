//! The task-structured model on the paper's workload (500 trajectories of
//! the chair, 5 features, one frame per leaf; one thread): the whole fit
//! (4 restarts, to convergence), one EM iteration, and one EM iteration of
//! the sparse engine on a Parallel of 8 and 11 leaves (1,025 and 11,265
//! states; `examples/scaling.rs` goes to 115k and times the dense engine).

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use hmm_core::sparse::{SparseFitConfig, SparseLearn, TransitionLearning};
use hmm_core::{Par, Sequence};
use obsgen::{ObsConfig, Signatures, seed, simulate_many};
use task_hmm::{LeafParams, Leaves, TaskFitConfig, TaskHmm, TrainedOn, fit};

fn load(name: &str) -> htm::Task {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/tasks");
    let text = std::fs::read_to_string(dir.join(name)).expect("task file");
    htm::load(&text, name, |inc, _| Ok((std::fs::read_to_string(dir.join(inc)).expect("included"), inc.to_owned())))
        .expect("a valid task")
}

fn data(task: &htm::Task, n: usize) -> Vec<Sequence> {
    let sigs = Signatures::for_task(task, 5, &mut seed::rng(1)).expect("signatures");
    let data = simulate_many(task, &sigs, &ObsConfig::new(5), n, 2).expect("data");
    data.iter().map(|t| Sequence::new(5, t.frames.clone()).expect("binary")).collect()
}

fn em_iteration_model(task: &htm::Task) -> TaskHmm {
    let params = task
        .leaves()
        .iter()
        .map(|l| (l.name.clone(), LeafParams { signature: vec![0.3, 0.6, 0.5, 0.2, 0.7], stay: Vec::new() }))
        .collect();
    let trained = TrainedOn { task: task.name().into(), canonical: task.canonical_form(), symmetries: Vec::new() };
    TaskHmm::new(task, &Leaves::new(5, Some(vec![0.01; 5]), 0, params, trained).expect("leaves")).expect("model")
}

fn bench(c: &mut Criterion) {
    let chair = load("chair.toml");
    let seqs = data(&chair, 500);
    let mut g = c.benchmark_group("task_hmm");
    g.bench_function("fit/chair-500", |b| b.iter(|| fit(&chair, &seqs, &TaskFitConfig::strict()).expect("fits")));
    let cfg = SparseFitConfig::new()
        .with_learn(SparseLearn { start: false, transitions: TransitionLearning::Fixed, emission: true })
        .with_parallelism(Par::Seq);
    let m = em_iteration_model(&chair);
    g.bench_function("em_iteration/chair-500", |b| b.iter(|| m.hmm().em_step(&seqs, &cfg).expect("a step")));
    g.finish();
    let mut g = c.benchmark_group("sparse_em_iteration");
    for n in [8usize, 11] {
        let mut text = String::from("root = \"p\"\n");
        for i in 0..n {
            text.push_str(&format!("[leaves.l{i:02}]\n"));
        }
        let names: Vec<String> = (0..n).map(|i| format!("\"l{i:02}\"")).collect();
        text.push_str(&format!("[nodes.p]\nparallel = [{}]\n", names.join(", ")));
        let task = htm::Task::from_toml(&text, "parallel.toml").expect("a valid task");
        let seqs = data(&task, 100);
        let m = em_iteration_model(&task);
        g.bench_with_input(BenchmarkId::new("parallel-leaves", m.hmm().n_states()), &seqs, |b, s| {
            b.iter(|| m.hmm().em_step(s, &cfg).expect("a step"))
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
