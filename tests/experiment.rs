//! `cargo xtask experiment` end to end on the smoke configuration.

use std::path::{Path, PathBuf};

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

/// The smoke config with its task paths made absolute and results in `dir`.
fn smoke_config(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(workspace().join("configs/smoke.toml")).unwrap();
    let tasks = workspace().join("configs/tasks");
    let text = text.replace("\"tasks/", &format!("\"{}/", tasks.display()));
    let cfg = dir.join("smoke.toml");
    std::fs::create_dir_all(dir).unwrap();
    let paper = "[paper]\nfigure1 = \"chair\"\nfigure2_transfer = \"chair_transfer\"\nfigure2_baseline = \"chair\"\n";
    std::fs::write(&cfg, format!("results = \"{}\"\n{text}\n{paper}", dir.join("out").display())).unwrap();
    cfg
}

fn run(cfg: &Path, threads: &str) {
    let args: Vec<String> =
        [cfg.to_str().unwrap(), "--threads", threads, "--fresh"].iter().map(|s| s.to_string()).collect();
    xtask::experiment::main(&args).unwrap();
}

#[test]
fn same_seed_same_csvs_for_any_thread_count_and_resume() {
    let base = std::env::temp_dir().join(format!("supportive-smoke-{}", std::process::id()));
    let cfg = smoke_config(&base);
    run(&cfg, "1");
    let out = base.join("out");
    let runs1 = std::fs::read_to_string(out.join("runs.csv")).unwrap();
    let sum1 = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    run(&cfg, "2");
    assert_eq!(runs1, std::fs::read_to_string(out.join("runs.csv")).unwrap());
    assert_eq!(sum1, std::fs::read_to_string(out.join("summary.csv")).unwrap());
    // Columns and predictors.
    assert!(sum1.starts_with(
        "test_task,predictor,states,demos,runs,mean_errors,sd_errors,min_errors,max_errors,train_deviation,test_deviation\n"
    ));
    for p in [
        ",hmm,",
        ",bayes_floor,",
        ",no_information,",
        "chair_transfer,hmm_adapted,",
        "\nchair_transfer,task_hmm,,3,",
        "\nchair,task_hmm,,10,",
    ] {
        assert!(sum1.contains(p), "{p} missing");
    }
    // Adaptation only where the test task is not the training task.
    assert!(!sum1.contains("\nchair,hmm_adapted,"));
    // At K = 1 the HMM makes exactly the no-information count (8 for the chair).
    for line in sum1.lines().filter(|l| l.contains(",hmm,1,") || l.contains(",hmm_adapted,1,")) {
        let cols: Vec<&str> = line.split(',').collect();
        assert_eq!(cols[5], "8.0000", "{line}");
    }
    for f in ["manifest.json", "figure_chair.svg", "figure_chair_transfer.svg", "comparison.svg"] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    let svg = std::fs::read_to_string(out.join("figure_chair.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("Bayes floor"));
    // Resume: delete one cell and the outputs; running again (without
    // --fresh) recomputes only that cell and gives the same tables.
    let cells = out.join("cells");
    let one = std::fs::read_dir(&cells).unwrap().next().unwrap().unwrap().path();
    std::fs::remove_file(&one).unwrap();
    std::fs::remove_file(out.join("runs.csv")).unwrap();
    let args: Vec<String> = [cfg.to_str().unwrap(), "--threads", "2"].iter().map(|s| s.to_string()).collect();
    xtask::experiment::main(&args).unwrap();
    assert_eq!(runs1, std::fs::read_to_string(out.join("runs.csv")).unwrap());
    let manifest = std::fs::read_to_string(out.join("manifest.json")).unwrap();
    assert!(manifest.contains("\"cells_reused\""));
    // Distance to the paper's Figure 1 (K = 1, 4, 8 read as 8, 4, 4 at
    // every demo count), recomputed here from summary.csv.
    let m: serde_json::Value = serde_json::from_str(&manifest).unwrap();
    let paper_k = |k: &str| if k == "1" { 8.0 } else { 4.0 };
    let sq: Vec<f64> = sum1
        .lines()
        .filter(|l| l.starts_with("chair,hmm,"))
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            (c[5].parse::<f64>().unwrap() - paper_k(c[2])).powi(2)
        })
        .collect();
    assert_eq!(sq.len(), 6);
    let want = (sq.iter().sum::<f64>() / 6.0).sqrt();
    let got = &m["distance_to_the_paper"]["figure1"];
    assert_eq!(got["cells"], 6);
    assert!((got["rms"].as_f64().unwrap() - want).abs() < 1e-3, "{got} vs {want}");
    // Figure 2 at compare_demos = 10: three K each for transfer and baseline.
    assert_eq!(m["distance_to_the_paper"]["figure2"]["cells"], 6);
    let _ = std::fs::remove_dir_all(&base);
}

#[test]
fn bad_configs_name_file_line_and_problem() {
    let base = std::env::temp_dir().join(format!("supportive-bad-{}", std::process::id()));
    std::fs::create_dir_all(&base).unwrap();
    let check = |body: &str, want: &str| {
        let p = base.join("bad.toml");
        std::fs::write(&p, body).unwrap();
        let err = xtask::experiment::main(&[p.to_str().unwrap().to_owned()]).unwrap_err();
        let err = format!("{err:#}");
        assert!(err.contains(want), "{err:?} should contain {want:?}");
        assert!(err.contains("bad.toml"), "{err:?} should name the file");
    };
    let ok = "train_task = \"a.toml\"\ntest_tasks = [\"a.toml\"]\ndemos = [3]\n";
    check(&format!("{ok}states = []\n"), "bad.toml:4:10: `states` must list");
    check(&format!("{ok}states = [0, 4]\n"), "every state count must be at least 1");
    check(&format!("{ok}states = [4]\nthreshold = 1.5\n"), "bad.toml:5:13");
    check(&format!("{ok}states = [4]\nsurprise = 1\n"), "unknown field");
    check(&format!("{ok}states = [4\n"), "bad.toml:");
    check(&format!("{ok}states = [4]\n[em]\ninit = \"magic\"\n"), "`em.init`");
    check(&format!("{ok}states = [4]\n[adapt]\nmax_iterations = 0\n"), "bad.toml:6:18: `adapt.max_iterations`");
    check(
        &format!("{ok}states = [4]\n[observation]\nduration = {{ kind = \"weird\" }}\n"),
        "`observation.duration.kind`",
    );
    check(&format!("{ok}states = [4]\n[observation]\nduration = {{ kind = \"fixed\" }}\n"), "needs `frames`");
    check(
        &format!("{ok}states = [4]\n[observation]\nduration = {{ kind = \"uniform\", min = 0, max = 3 }}\n"),
        "bad.toml:6:12: duration: uniform 0..=3",
    );
    check(
        &format!("{ok}states = [4]\n[observation]\nduration = {{ kind = \"geometric\", mean = 2.0, min = 1 }}\n"),
        "only its own fields",
    );
    check(&format!("{ok}states = [4]\n[task_hmm]\nrestarts = 0\n"), "bad.toml:6:12: `task_hmm.restarts`");
    check(&format!("{ok}states = [4]\n[task_hmm]\npooling = \"mixed\"\n"), "`task_hmm.pooling` must be one of");
    check(
        &format!("{ok}states = [4]\n[task_hmm]\ntree = \"learned\"\n"),
        "bad.toml:6:8: `task_hmm.tree` must be one of",
    );
    check(
        &format!("{ok}states = [4]\n[paper]\nfigure2_transfer = \"a\"\n"),
        "bad.toml:6:20: Figure 2 is compared as a pair",
    );
    check(&format!("{ok}states = [4]\n[paper]\nfigure3 = \"a\"\n"), "unknown field");
    check(
        &format!("{ok}states = [4]\n[deviations]\ntest = [0.1]\nadapt = 50\n"),
        "bad.toml:7:9: `deviations.adapt` adapts the robust task model",
    );
    check(&format!("{ok}states = [4]\n"), "cannot read task file");
    // A `[paper]` test task that the config does not test.
    let chair = workspace().join("configs/tasks/chair.toml");
    let real = format!("train_task = {chair:?}\ntest_tasks = [{chair:?}]\ndemos = [3]\nstates = [4]\n");
    check(
        &format!("{real}[paper]\nfigure1 = \"chiar\"\n"),
        "`paper.figure1` is `chiar`, which is not a test task (chair)",
    );
    let _ = std::fs::remove_dir_all(&base);
}

/// `task_hmm.tree = "compare"`: beside `task_hmm` on the task file, the
/// task learned from the training frames alone (six leaves, Sequential in
/// Parallel in Sequential) is scored on the training task and, with
/// `induce_tree`, on another arrangement whose tree is built up over the
/// learned leaves: on these data the task learned is the true one, so its
/// fit is as probable as the task file's (the same log-likelihood in
/// runs.csv, to rounding). `tree = "induced"` alone drops `task_hmm`.
#[test]
fn the_task_learned_from_the_frames_is_scored_beside_the_given_one() {
    let base = std::env::temp_dir().join(format!("supportive-induced-{}", std::process::id()));
    std::fs::create_dir_all(&base).unwrap();
    let parts = "[leaves.a]\n[leaves.b]\nbehaviours = [\"hold\"]\n[leaves.c]\n[leaves.d]\nbehaviours = [\"hold\"]\n\
                 [leaves.e]\nbehaviours = [\"bring\"]\n[leaves.f]\n[nodes.ab]\nsequential = [\"a\", \"b\"]\n[nodes.cd]\nsequential = [\"c\", \"d\"]\n\
                 [nodes.abcd]\nparallel = [\"ab\", \"cd\"]\n[nodes.ef]\nparallel = [\"e\", \"f\"]\n";
    let task = |name: &str, order: &str| {
        let path = base.join(format!("{name}.toml"));
        let text = format!("name = {name:?}\nroot = \"r\"\n{parts}[nodes.r]\nsequential = [{order}]\n");
        std::fs::write(&path, text).unwrap();
        path
    };
    let (t, o) = (task("six", "\"abcd\", \"ef\""), task("six_other", "\"ef\", \"abcd\""));
    let body = |out: &str, tree: &str| {
        format!(
            "results = {:?}\ntrain_task = {t:?}\ntest_tasks = [{t:?}, {o:?}]\nfeatures = 6\ntrain_size = 200\n\
             demos = [5]\nstates = [1]\nruns = 1\ntest_trajectories = 10\n[task_hmm]\ntree = {tree:?}\ninduce_tree = 40\n",
            base.join(out)
        )
    };
    let cfg = base.join("compare.toml");
    std::fs::write(&cfg, body("compare", "compare")).unwrap();
    run(&cfg, "2");
    let runs = std::fs::read_to_string(base.join("compare/runs.csv")).unwrap();
    let ll = |task: &str, pred: &str| -> f64 {
        let l = runs.lines().find(|l| l.starts_with(&format!("{task},{pred},"))).unwrap_or_else(|| panic!("{runs}"));
        l.split(',').nth(6).unwrap().parse().unwrap()
    };
    let (given, induced) = (ll("six", "task_hmm"), ll("six", "task_hmm_induced"));
    assert!((given - induced).abs() < 1e-6 * given.abs(), "{given} vs {induced}");
    assert!(runs.contains("\nsix_other,task_hmm_induced,,5,0,"), "{runs}");
    assert!(runs.contains("\nsix_other,task_hmm_induced_tree,,5,0,"), "{runs}");
    assert!(base.join("compare/cells/run000_task_hmm_induced.json").exists());
    let cfg = base.join("induced.toml");
    std::fs::write(&cfg, body("induced", "induced").replace("induce_tree = 40\n", "")).unwrap();
    run(&cfg, "1");
    let runs = std::fs::read_to_string(base.join("induced/runs.csv")).unwrap();
    assert!(runs.contains("\nsix,task_hmm_induced,,5,0,") && !runs.contains(",task_hmm,"), "{runs}");
    assert!(!runs.contains("\nsix_other,task_hmm_induced,"), "{runs}");
    let _ = std::fs::remove_dir_all(&base);
}

/// `deviations.adapt`: the robust model's rates adapted per test rate above
/// 0 give `task_hmm_adapted` rows at those rates only, beside the robust
/// model trained at 0.
#[test]
fn adapted_rates_are_scored_at_each_deviating_test_rate() {
    let base = std::env::temp_dir().join(format!("supportive-adapt-{}", std::process::id()));
    std::fs::create_dir_all(&base).unwrap();
    let task = workspace().join("configs/tasks/chair.toml");
    let cfg = base.join("adapt.toml");
    let body = format!(
        "results = {:?}\ntrain_task = {task:?}\ntest_tasks = [{task:?}]\ntrain_size = 60\ndemos = [3]\n\
         states = [1]\nruns = 1\ntest_trajectories = 5\n[task_hmm]\ndeviations = true\nrestarts = 1\n\
         max_iterations = 15\n[deviations]\ntest = [0.0, 0.2]\nadapt = 20\n",
        base.join("out")
    );
    std::fs::write(&cfg, body).unwrap();
    run(&cfg, "2");
    let sum = std::fs::read_to_string(base.join("out/summary.csv")).unwrap();
    let adapted: Vec<&str> = sum.lines().filter(|l| l.contains(",task_hmm_adapted,")).collect();
    assert_eq!(adapted.len(), 1, "{sum}");
    assert!(adapted[0].starts_with("chair,task_hmm_adapted,,3,1,") && adapted[0].ends_with(",0,0.2"), "{sum}");
    assert_eq!(sum.lines().filter(|l| l.starts_with("chair,task_hmm,")).count(), 2, "{sum}");
    let _ = std::fs::remove_dir_all(&base);
}

/// `labels.behaviours` scores a subset: with the authors' rules (18 labels
/// per trajectory) restricted to `hold` and `bring_dowel` (4 + 4), one state
/// and no information make exactly 8 errors, and only those two are labelled.
#[test]
fn a_subset_of_behaviours_is_labelled_and_scored() {
    let base = std::env::temp_dir().join(format!("supportive-subset-{}", std::process::id()));
    std::fs::create_dir_all(&base).unwrap();
    let task = workspace().join("configs/tasks/chair_authors.toml");
    let cfg = base.join("subset.toml");
    let body = format!(
        "results = {:?}\ntrain_task = {task:?}\ntest_tasks = [{task:?}]\ntrain_size = 40\ndemos = [3]\n\
         states = [1]\nruns = 2\ntest_trajectories = 5\n[labels]\nbehaviours = [\"hold\", \"bring_dowel\"]\n\
         [task_hmm]\nenabled = false\n",
        base.join("out")
    );
    std::fs::write(&cfg, body).unwrap();
    run(&cfg, "2");
    let sum = std::fs::read_to_string(base.join("out/summary.csv")).unwrap();
    for p in ["chair_authors,hmm,1,3,2,8.0000,", "chair_authors,no_information,,,2,8.0000,"] {
        assert!(sum.contains(p), "{p} missing in {sum}");
    }
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(base.join("out/manifest.json")).unwrap()).unwrap();
    assert_eq!(m["behaviours"], serde_json::json!(["bring_dowel", "hold"]));
    let _ = std::fs::remove_dir_all(&base);
}

/// A horizon of one frame is the prediction of delay 1 (to rounding: the
/// threshold is one no estimate from a few demos sits on), and with one
/// frame per leaf every frame is its own step: every score equals the delay
/// config's to the digit. A longer horizon is due more, so offering
/// nothing costs more; a horizon beside `delay` is refused.
#[test]
fn a_one_frame_horizon_scores_as_delay_one() {
    let base = std::env::temp_dir().join(format!("supportive-horizon-{}", std::process::id()));
    std::fs::create_dir_all(&base).unwrap();
    let task = workspace().join("configs/tasks/chair.toml");
    let body = |out: &str, extra: &str| {
        format!(
            "results = {:?}\ntrain_task = {task:?}\ntest_tasks = [{task:?}]\ntrain_size = 60\ndemos = [3]\n\
             states = [1, 4]\nruns = 1\ntest_trajectories = 8\nthreshold = 0.5123\n{extra}\n[em]\nmax_iterations = 10\n\
             [task_hmm]\nrestarts = 1\nmax_iterations = 15\n",
            base.join(out)
        )
    };
    let summary = |name: &str, extra: &str| {
        let cfg = base.join(format!("{name}.toml"));
        std::fs::write(&cfg, body(name, extra)).unwrap();
        run(&cfg, "2");
        std::fs::read_to_string(base.join(name).join("summary.csv")).unwrap()
    };
    let delay = summary("delay", "delay = 1");
    let one = summary("one", "[horizon]\nseconds = 0.5\nframe_rate = 2.0");
    assert_eq!(delay, one);
    let three = summary("three", "[horizon]\nseconds = 1.5\nframe_rate = 2.0");
    let nothing = |s: &str| -> f64 {
        let l = s.lines().find(|l| l.starts_with("chair,no_information,")).unwrap();
        l.split(',').nth(5).unwrap().parse().unwrap()
    };
    assert!(nothing(&three) > nothing(&delay) + 1.0, "{three}");
    let both = base.join("both.toml");
    std::fs::write(&both, body("both", "delay = 1\n[horizon]\nseconds = 1.0\nframe_rate = 2.0")).unwrap();
    let args = vec![both.to_str().unwrap().to_owned(), "--fresh".to_owned()];
    let e = xtask::experiment::main(&args).unwrap_err().to_string();
    assert!(e.contains("either `delay`"), "{e}");
    let _ = std::fs::remove_dir_all(&base);
}

/// A sensor-data experiment: Gaussian features, lost values, categorical
/// features with lost values, counts. The
/// family's HMM, the binarised paper's HMM (Gaussian, nothing lost), the
/// floor and no information are scored; the same seed gives the same CSVs
/// for any thread count; at K = 1 the HMM offers what no information
/// offers; the task-structured model (Gaussian, categorical or Poisson
/// signatures, or Bernoulli ones over lost values) is scored too, and its
/// robust form on Gaussian, categorical and count features.
#[test]
fn sensor_data_experiments_score_the_family_hmm_and_the_floor() {
    let errors_in = |sum: &str, p: &str| -> f64 {
        let l = sum.lines().find(|l| l.starts_with(p)).unwrap_or_else(|| panic!("{p} missing in {sum}"));
        l.split(',').nth(5).unwrap().parse().unwrap()
    };
    let base = std::env::temp_dir().join(format!("supportive-sensor-{}", std::process::id()));
    std::fs::create_dir_all(&base).unwrap();
    let tasks = workspace().join("configs/tasks");
    for (name, obs, binarised) in [
        ("gauss", "features = \"gaussian:0.4\"", true),
        ("lost", "dropout = \"0.3:0.5\"", false),
        ("symbols", "features = \"categorical:4:0.7\"\ndropout = 0.1", false),
        ("counts", "features = \"poisson:3\"", false),
        ("mixed", "features = \"binary*2,gaussian:0.4*2,categorical:3:0.7*1\"\ndropout = 0.1", false),
        ("spread", "features = \"gaussian:0.3..0.6\"", true),
    ] {
        let cfg = base.join(format!("{name}.toml"));
        let text = format!(
            "results = \"{out}\"\nname = \"{name}\"\ntrain_task = \"{t}/chair.toml\"\n\
             test_tasks = [\"{t}/chair.toml\", \"{t}/chair_transfer.toml\"]\n\
             features = 5\ntrain_size = 60\ndemos = [5]\nstates = [1, 8]\nruns = 2\ntest_trajectories = 5\n\
             seed = 3\ncompare_demos = 5\n[observation]\n{obs}\n[em]\nmax_iterations = 20\ninit = \"segmental\"\n\
             [task_hmm]\nmax_iterations = 30\nrearrange = 10\n",
            out = base.join(name).display(),
            t = tasks.display()
        );
        std::fs::write(&cfg, &text).unwrap();
        run(&cfg, "1");
        let sum = std::fs::read_to_string(base.join(name).join("summary.csv")).unwrap();
        run(&cfg, "2");
        assert_eq!(sum, std::fs::read_to_string(base.join(name).join("summary.csv")).unwrap());
        for p in [
            "\nchair,hmm,8,5,",
            "\nchair,task_hmm,",
            "\nchair,bayes_floor,",
            "\nchair,no_information,",
            "\nchair_transfer,task_hmm_rearranged,",
        ] {
            assert!(sum.contains(p), "{name}: {p} missing in {sum}");
        }
        assert_eq!(sum.contains("\nchair,hmm_binarised,8,5,"), binarised, "{name}");
        let k1 = sum.lines().find(|l| l.starts_with("chair,hmm,1,")).unwrap();
        assert_eq!(k1.split(',').nth(5).unwrap(), "8.0000", "{k1}");
        // The task-structured model stays within reach of the floor.
        let (task, floor) = (errors_in(&sum, "chair,task_hmm,"), errors_in(&sum, "chair,bayes_floor,"));
        assert!(task < floor + 1.5, "{name}: task_hmm {task}, floor {floor}");
        // Its robust form reads Gaussian, categorical and count features too.
        if name != "lost" {
            std::fs::write(&cfg, text.replace("[task_hmm]\n", "[task_hmm]\ndeviations = \"compare\"\n")).unwrap();
            run(&cfg, "2");
            let sum = std::fs::read_to_string(base.join(name).join("summary.csv")).unwrap();
            let (robust, floor) = (errors_in(&sum, "chair,task_hmm_robust,"), errors_in(&sum, "chair,bayes_floor,"));
            assert!(robust < floor + 1.5, "{name}: task_hmm_robust {robust}, floor {floor}");
        }
    }
    // A list of dropouts is a sweep: one experiment per entry, each the
    // experiment of that dropout alone, their summaries side by side.
    let single = |name: &str, dropout: &str| -> PathBuf {
        let cfg = base.join(format!("{name}.toml"));
        let text = format!(
            "results = \"{out}\"\nname = \"{name}\"\ntrain_task = \"{t}/chair.toml\"\n\
             test_tasks = [\"{t}/chair.toml\"]\nfeatures = 5\ntrain_size = 40\ndemos = [5]\nstates = [4]\nruns = 2\n\
             test_trajectories = 5\nseed = 3\ncompare_demos = 5\n[observation]\ndropout = {dropout}\n\
             [em]\nmax_iterations = 10\n[task_hmm]\nmax_iterations = 10\n",
            out = base.join(name).display(),
            t = tasks.display()
        );
        std::fs::write(&cfg, text).unwrap();
        cfg
    };
    run(&single("sweep", "[0, \"0.2:0.5\"]"), "2");
    run(&single("alone", "\"0.2:0.5\""), "2");
    let sweep = std::fs::read_to_string(base.join("sweep").join("sweep.csv")).unwrap();
    let alone = std::fs::read_to_string(base.join("alone").join("summary.csv")).unwrap();
    let part = std::fs::read_to_string(base.join("sweep").join("0.2_0.5").join("summary.csv")).unwrap();
    assert_eq!(part, alone);
    assert!(sweep.starts_with("dropout,test_task,predictor,"), "{sweep}");
    let rows: Vec<&str> = sweep.lines().filter(|l| l.starts_with("0.2_0.5,")).collect();
    let want: Vec<String> = alone.lines().skip(1).map(|l| format!("0.2_0.5,{l}")).collect();
    assert_eq!(rows, want);
    assert!(sweep.lines().any(|l| l.starts_with("0,chair,bayes_floor,")), "{sweep}");
    for bad in ["[0.1, 0.1]", "[]", "[\"x\"]"] {
        let text = std::fs::read_to_string(single("bad", bad)).unwrap();
        let e = xtask::experiment::check_config(&text, &base.join("bad.toml")).unwrap_err().to_string();
        assert!(e.contains("bad.toml:") && e.contains("observation.dropout"), "{bad}: {e}");
    }
    let _ = std::fs::remove_dir_all(&base);
}
