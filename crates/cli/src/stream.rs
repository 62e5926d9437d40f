//! The loop of `supportive predict`: one frame per input line, one flushed
//! JSON line per frame, and what a bad line does (`--on-error`).

use std::io::{BufRead, Write};

use anyhow::Context as _;
use labels::Decision;

use crate::data::input_error;

/// The longest input line read, in bytes (newline excluded): a longer one is
/// an error of that line, read past in bounded chunks, never held whole.
pub const MAX_LINE: usize = 1 << 20;

/// What a bad input line does.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum OnError {
    /// Stop with the error (exit code 2).
    Stop,
    /// Answer the line with `{"error": ..., "line": N}`, keep the sequence
    /// as it was, and go on.
    Skip,
}

/// A frame-by-frame predictor: an HMM with its behaviours, or a task model.
/// `update` leaves the predictor as it was when it fails.
pub trait Predictor {
    fn update(&mut self, frame: &[u8]) -> anyhow::Result<Vec<f64>>;
    /// Whether frames are real values (NaN missing), for
    /// [`Predictor::update_values`], rather than 0/1 ones.
    fn real_values(&self) -> bool {
        false
    }
    /// Consumes a frame of real values (models of [`Predictor::real_values`]).
    fn update_values(&mut self, _frame: &[f64]) -> anyhow::Result<Vec<f64>> {
        anyhow::bail!("this model takes frames of 0s and 1s")
    }
    fn reset(&mut self);
    fn steps(&self) -> usize;
    /// The probability that the last frame is off the task tree and its
    /// most probable kind (robust task models only).
    fn deviation(&self) -> Option<(f64, &'static str)> {
        None
    }
}

impl Predictor for labels::OnlinePredictor<'_> {
    fn update(&mut self, frame: &[u8]) -> anyhow::Result<Vec<f64>> {
        Ok(labels::OnlinePredictor::update(self, frame)?)
    }
    fn reset(&mut self) {
        labels::OnlinePredictor::reset(self);
    }
    fn steps(&self) -> usize {
        labels::OnlinePredictor::steps(self)
    }
}

impl Predictor for labels::OnlinePredictor<'_, hmm_core::Hmm> {
    fn update(&mut self, frame: &[u8]) -> anyhow::Result<Vec<f64>> {
        let v: Vec<f64> = frame.iter().map(|&b| f64::from(b)).collect();
        self.update_values(&v)
    }
    fn real_values(&self) -> bool {
        true
    }
    fn update_values(&mut self, frame: &[f64]) -> anyhow::Result<Vec<f64>> {
        Ok(labels::OnlinePredictor::update(self, frame)?)
    }
    fn reset(&mut self) {
        labels::OnlinePredictor::reset(self);
    }
    fn steps(&self) -> usize {
        labels::OnlinePredictor::steps(self)
    }
}

impl Predictor for task_hmm::OnlinePredictor<'_> {
    fn update(&mut self, frame: &[u8]) -> anyhow::Result<Vec<f64>> {
        Ok(task_hmm::OnlinePredictor::update(self, frame)?)
    }
    /// Gaussian, categorical and Poisson signatures read values (real
    /// numbers, symbols or counts; empty or `null` lost).
    fn real_values(&self) -> bool {
        self.model().leaves().signature_kind() != task_hmm::SignatureKind::Bernoulli
    }
    fn update_values(&mut self, frame: &[f64]) -> anyhow::Result<Vec<f64>> {
        Ok(task_hmm::OnlinePredictor::update_values(self, frame)?)
    }
    fn reset(&mut self) {
        task_hmm::OnlinePredictor::reset(self);
    }
    fn steps(&self) -> usize {
        task_hmm::OnlinePredictor::steps(self)
    }
    fn deviation(&self) -> Option<(f64, &'static str)> {
        task_hmm::OnlinePredictor::deviation(self)
    }
}

/// The settings of one stream.
pub struct Settings<'a> {
    /// Behaviour names, in the predictor's order.
    pub names: &'a [String],
    pub n_features: usize,
    pub threshold: f64,
    pub on_error: OnError,
}

/// Reads one line into `buf` (without its `\n` or `\r\n`), keeping at most
/// [`MAX_LINE`] bytes. `Ok(None)` at the end of the input; `Ok(Some(false))`
/// when the line was longer (its rest consumed and dropped).
fn read_line(r: &mut impl BufRead, buf: &mut Vec<u8>) -> std::io::Result<Option<bool>> {
    buf.clear();
    let (mut any, mut fits) = (false, true);
    loop {
        let chunk = match r.fill_buf() {
            Ok(c) => c,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e),
        };
        if chunk.is_empty() {
            return Ok(any.then_some(fits));
        }
        any = true;
        let (take, done) = match chunk.iter().position(|&b| b == b'\n') {
            Some(i) => (i, true),
            None => (chunk.len(), false),
        };
        if fits && buf.len() + take <= MAX_LINE {
            buf.extend_from_slice(&chunk[..take]);
        } else {
            fits = false;
            buf.clear();
        }
        r.consume(take + usize::from(done));
        if done {
            if buf.last() == Some(&b'\r') {
                buf.pop();
            }
            return Ok(Some(fits));
        }
    }
}

/// Runs the stream from `input` to `out`. A blank line, or a sequence id
/// other than the last, starts a new sequence; a first line starting with
/// `sequence` is a data-file header. A bad line (too long, not UTF-8, not a
/// frame, or a frame the model finds impossible) stops the stream with its
/// error, or with [`OnError::Skip`] is answered with an error line.
///
/// # Errors
/// The first bad line under [`OnError::Stop`]; reading or writing failures.
pub fn run(
    mut input: impl BufRead,
    mut out: impl Write,
    online: &mut dyn Predictor,
    s: &Settings<'_>,
) -> anyhow::Result<()> {
    let rule = Decision::Threshold(s.threshold);
    let mut current: Option<String> = None;
    let mut buf = Vec::new();
    let mut line_no = 0u64;
    while let Some(fits) = read_line(&mut input, &mut buf).context("reading stdin")? {
        line_no += 1;
        let answer = (|| -> anyhow::Result<Option<serde_json::Value>> {
            if !fits {
                return Err(input_error("stdin", Some(line_no), format!("line longer than {MAX_LINE} bytes")));
            }
            let line = std::str::from_utf8(&buf)
                .map_err(|e| input_error("stdin", Some(line_no), format!("not UTF-8: {e}")))?;
            if line.trim().is_empty() {
                online.reset();
                current = None;
                return Ok(None);
            }
            if line_no == 1 && line.starts_with("sequence") {
                return Ok(None); // a data-file header
            }
            let (id, frame) = if online.real_values() {
                let (id, v) = parse_values(line, s.n_features, line_no)?;
                (id, Frame::Values(v))
            } else {
                let (id, b) = parse_frame(line, s.n_features, line_no)?;
                (id, Frame::Bits(b))
            };
            if id.is_some() && id != current {
                online.reset();
                current.clone_from(&id);
            }
            let p = match frame {
                Frame::Bits(bits) => online.update(&bits),
                Frame::Values(values) => online.update_values(&values),
            }
            .map_err(|e| input_error("stdin", Some(line_no), e.to_string()))?;
            let offer: Vec<&str> =
                rule.decide(&p).iter().zip(s.names).filter(|(o, _)| **o).map(|(_, b)| b.as_str()).collect();
            let probs: serde_json::Map<String, serde_json::Value> =
                s.names.iter().zip(&p).map(|(b, &v)| (b.clone(), serde_json::json!(v))).collect();
            let mut msg = serde_json::json!({
                "sequence": current,
                "step": online.steps() - 1,
                "probabilities": probs,
                "offer": offer,
            });
            if let Some((p, kind)) = online.deviation() {
                msg["off_tree"] = serde_json::json!(p);
                msg["kind"] = serde_json::json!(kind);
            }
            Ok(Some(msg))
        })();
        let msg = match answer {
            Ok(Some(msg)) => msg,
            Ok(None) => continue,
            Err(e) if s.on_error == OnError::Skip => {
                let text =
                    e.downcast_ref::<crate::data::InputError>().map_or_else(|| e.to_string(), |i| i.message.clone());
                serde_json::json!({ "error": text, "line": line_no })
            }
            Err(e) => return Err(e),
        };
        writeln!(out, "{msg}")?;
        out.flush()?;
    }
    Ok(())
}

/// A parsed frame: 0/1 features, or real values (NaN missing) for models
/// of [`Predictor::real_values`].
enum Frame {
    Bits(Vec<u8>),
    Values(Vec<f64>),
}

/// Parses one stdin line into (sequence id, frame of 0s and 1s).
fn parse_frame(line: &str, f: usize, line_no: u64) -> anyhow::Result<(Option<String>, Vec<u8>)> {
    let bad = |m: String| input_error("stdin", Some(line_no), m);
    parse_with(line, f, line_no, |vals| {
        vals.iter()
            .enumerate()
            .map(|(j, v)| match v.trim() {
                "0" => Ok(0),
                "1" => Ok(1),
                o => Err(bad(format!("feature {j} is `{}`, not 0 or 1", shorten(o)))),
            })
            .collect()
    })
}

/// Parses one stdin line into (sequence id, frame of real values): an
/// empty CSV field or a JSON `null` is a missing value (NaN).
fn parse_values(line: &str, f: usize, line_no: u64) -> anyhow::Result<(Option<String>, Vec<f64>)> {
    let bad = |m: String| input_error("stdin", Some(line_no), m);
    parse_with(line, f, line_no, |vals| {
        vals.iter()
            .enumerate()
            .map(|(j, v)| match v.trim() {
                "" | "null" => Ok(f64::NAN),
                o => o
                    .parse::<f64>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| bad(format!("feature {j} is `{}`, not a finite number or empty", shorten(o)))),
            })
            .collect()
    })
}

/// The line's sequence id and its feature fields, converted by `convert`.
fn parse_with<T>(
    line: &str,
    f: usize,
    line_no: u64,
    convert: impl Fn(&[&str]) -> anyhow::Result<Vec<T>>,
) -> anyhow::Result<(Option<String>, Vec<T>)> {
    let bad = |m: String| input_error("stdin", Some(line_no), m);
    let to_bits = convert;
    let t = line.trim();
    if t.starts_with('[') || t.starts_with('{') {
        let v: serde_json::Value = serde_json::from_str(t).map_err(|e| bad(format!("invalid JSON: {e}")))?;
        let (id, arr) = match &v {
            serde_json::Value::Array(a) => (None, a),
            serde_json::Value::Object(o) => {
                let id = o.get("sequence").map(|s| s.as_str().map_or_else(|| s.to_string(), str::to_owned));
                let a = o
                    .get("frame")
                    .and_then(|a| a.as_array())
                    .ok_or_else(|| bad("object without a `frame` array".into()))?;
                (id, a)
            }
            _ => return Err(bad("expected a JSON array or object".into())),
        };
        if arr.len() != f {
            return Err(bad(format!("{} features, the model has {f}", arr.len())));
        }
        let vals: Vec<String> = arr.iter().map(ToString::to_string).collect();
        let vals: Vec<&str> = vals.iter().map(String::as_str).collect();
        return Ok((id, to_bits(&vals)?));
    }
    let fields: Vec<&str> = t.split(',').collect();
    match fields.len() {
        n if n == f => Ok((None, to_bits(&fields)?)),
        n if n == f + 1 => Ok((Some(fields[0].to_owned()), to_bits(&fields[1..])?)),
        n if n == f + 2 => Ok((Some(fields[0].to_owned()), to_bits(&fields[2..])?)),
        n => Err(bad(format!("{n} fields; expected {f} features, optionally after `sequence` or `sequence,step`"))),
    }
}

/// A value quoted in a message, cut to 40 characters.
fn shorten(v: &str) -> String {
    if v.chars().count() <= 40 { v.to_owned() } else { format!("{}...", v.chars().take(40).collect::<String>()) }
}

#[cfg(test)]
mod tests_support {
    use super::Predictor;

    /// Counts frames; a frame of all ones is "impossible" (an error that
    /// leaves it as it was); predicts `steps / 10` for one behaviour.
    pub(super) struct Counter(pub usize);

    impl Predictor for Counter {
        fn update(&mut self, frame: &[u8]) -> anyhow::Result<Vec<f64>> {
            anyhow::ensure!(frame.contains(&0), "impossible frame");
            self.0 += 1;
            Ok(vec![self.0 as f64 / 10.0])
        }
        fn reset(&mut self) {
            self.0 = 0;
        }
        fn steps(&self) -> usize {
            self.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::tests_support::Counter;
    use super::*;

    fn lines(input: &[u8], on_error: OnError) -> (anyhow::Result<()>, Vec<serde_json::Value>) {
        let names = vec!["x".to_owned()];
        let s = Settings { names: &names, n_features: 2, threshold: 0.15, on_error };
        let mut out = Vec::new();
        let r = run(input, &mut out, &mut Counter(0), &s);
        let v = String::from_utf8(out).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
        (r, v)
    }

    /// Every frame form of the format, parsed by hand: bare CSV, CSV after a
    /// sequence id, after an id and a step (the step is not a feature), a
    /// JSON array, a JSON object with and without an id.
    #[test]
    fn every_frame_form_parses() {
        let p = |l: &str| parse_frame(l, 2, 1).map_err(|e| e.to_string());
        assert_eq!(p("0,1").unwrap(), (None, vec![0, 1]));
        assert_eq!(p("a,1,0").unwrap(), (Some("a".to_owned()), vec![1, 0]));
        assert_eq!(p("a,7,1,1").unwrap(), (Some("a".to_owned()), vec![1, 1]));
        assert_eq!(p(" [1, 0] ").unwrap(), (None, vec![1, 0]));
        assert_eq!(p(r#"{"sequence": "s", "frame": [0, 0]}"#).unwrap(), (Some("s".to_owned()), vec![0, 0]));
        assert_eq!(p(r#"{"sequence": 12, "frame": [1, 0]}"#).unwrap(), (Some("12".to_owned()), vec![1, 0]));
        assert_eq!(p(r#"{"frame": [0, 1]}"#).unwrap(), (None, vec![0, 1]));
        assert!(p("a,7,8,1,1").unwrap_err().contains("5 fields; expected 2 features"));
        // With 3 features (2 would make f + 2 = 2 f): the id and step forms.
        assert_eq!(parse_frame("a,7,1,0,1", 3, 1).unwrap(), (Some("a".to_owned()), vec![1, 0, 1]));
        assert_eq!(parse_frame("a,1,0,1", 3, 1).unwrap(), (Some("a".to_owned()), vec![1, 0, 1]));
        assert!(p(r#"{"frame": [0]}"#).unwrap_err().contains("1 features, the model has 2"));
    }

    /// Input that fails once with `kind` before its bytes.
    struct FailsOnce {
        kind: Option<std::io::ErrorKind>,
        bytes: &'static [u8],
    }

    impl std::io::Read for FailsOnce {
        fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
            let n = self.fill_buf()?.len().min(buf.len());
            buf[..n].copy_from_slice(&self.bytes[..n]);
            self.consume(n);
            Ok(n)
        }
    }

    impl BufRead for FailsOnce {
        fn fill_buf(&mut self) -> std::io::Result<&[u8]> {
            match self.kind.take() {
                Some(kind) => Err(kind.into()),
                None => Ok(self.bytes),
            }
        }
        fn consume(&mut self, n: usize) {
            self.bytes = &self.bytes[n..];
        }
    }

    /// An interrupted read is retried; any other failure ends the stream.
    #[test]
    fn interrupted_reads_are_retried_and_failures_end_the_stream() {
        let names = vec!["x".to_owned()];
        let s = Settings { names: &names, n_features: 2, threshold: 0.15, on_error: OnError::Skip };
        let go = |kind| {
            let mut out = Vec::new();
            let r = run(FailsOnce { kind: Some(kind), bytes: b"0,1\n1,0\n" }, &mut out, &mut Counter(0), &s);
            (r, String::from_utf8(out).unwrap().lines().count())
        };
        let (r, n) = go(std::io::ErrorKind::Interrupted);
        r.unwrap();
        assert_eq!(n, 2);
        let (r, n) = go(std::io::ErrorKind::BrokenPipe);
        assert!(format!("{:#}", r.unwrap_err()).contains("reading stdin"));
        assert_eq!(n, 0);
    }

    #[test]
    fn skip_answers_bad_lines_in_order_and_keeps_the_sequence() {
        let mut input = b"sequence,f0,f1\n0,1\n0,7\n1,1\n".to_vec();
        input.extend(vec![b'0'; MAX_LINE + 1]);
        input.extend(b"\n\xff,0\n[0, 0]\n\na,0,1\nb,0,1\n0,1");
        let (r, v) = lines(&input, OnError::Skip);
        r.unwrap();
        let step = |i: usize| v[i]["step"].as_u64().unwrap();
        assert_eq!(step(0), 0);
        assert_eq!((v[1]["line"].as_u64(), v[1]["error"].as_str()), (Some(3), Some("feature 1 is `7`, not 0 or 1")));
        assert_eq!(v[2]["line"], 4, "an impossible frame");
        assert_eq!(v[2]["error"], "impossible frame");
        assert_eq!(v[3]["line"], 5);
        assert_eq!(v[3]["error"], format!("line longer than {MAX_LINE} bytes"));
        assert!(v[4]["error"].as_str().unwrap().starts_with("not UTF-8"), "{}", v[4]);
        // The sequence went on through the bad lines: step 1, offered above 0.15.
        assert_eq!((step(5), &v[5]["offer"]), (1, &serde_json::json!(["x"])));
        // A blank line, then a new id each time, then no id (and no newline at the end).
        assert_eq!((step(6), &v[6]["sequence"]), (0, &serde_json::json!("a")));
        assert_eq!((step(7), &v[7]["sequence"]), (0, &serde_json::json!("b")));
        assert_eq!((step(8), &v[8]["sequence"]), (1, &serde_json::json!("b")));
        assert_eq!(v.len(), 9);
    }

    #[test]
    fn stop_ends_at_the_first_bad_line_with_its_number() {
        let (r, v) = lines(b"0,1\n0,1\n1,1\n0,0\n", OnError::Stop);
        assert_eq!(r.unwrap_err().to_string(), "stdin:3: impossible frame");
        assert_eq!(v.len(), 2);
    }

    #[test]
    fn lines_are_bounded_and_crlf_is_stripped() {
        let mut input = std::io::Cursor::new(b"ab\r\ncd".to_vec());
        let mut buf = Vec::new();
        assert_eq!(read_line(&mut input, &mut buf).unwrap(), Some(true));
        assert_eq!(buf, b"ab");
        assert_eq!(read_line(&mut input, &mut buf).unwrap(), Some(true));
        assert_eq!(buf, b"cd");
        assert_eq!(read_line(&mut input, &mut buf).unwrap(), None);
        // Exactly MAX_LINE fits; one more does not, and the next line is whole.
        let mut long = vec![b'1'; MAX_LINE];
        long.extend(b"\n");
        long.extend(vec![b'1'; MAX_LINE + 1]);
        long.extend(b"\nok\n");
        let mut input = std::io::BufReader::with_capacity(4096, long.as_slice());
        assert_eq!(read_line(&mut input, &mut buf).unwrap(), Some(true));
        assert_eq!(buf.len(), MAX_LINE);
        assert_eq!(read_line(&mut input, &mut buf).unwrap(), Some(false));
        assert!(buf.capacity() <= 2 * MAX_LINE);
        assert_eq!(read_line(&mut input, &mut buf).unwrap(), Some(true));
        assert_eq!(buf, b"ok");
    }
}

#[cfg(test)]
mod fuzz {
    use proptest::prelude::*;
    use proptest::test_runner::{Config, RngSeed};

    use super::tests_support::Counter;
    use super::*;

    proptest! {
        #![proptest_config(Config { cases: 512, rng_seed: RngSeed::Fixed(0x57e), failure_persistence: None, ..Config::default() })]

        /// Any input under `skip`: no panic, no error, and one answer per
        /// line that is not blank or a header, each a prediction or an error
        /// naming its line.
        #[test]
        fn any_input_is_answered_line_by_line(
            parts in prop::collection::vec(
                prop_oneof![
                    Just(b"0,1".to_vec()), Just(b"1,1".to_vec()), Just(b"[0, 1]".to_vec()),
                    Just(b"{\"sequence\": 3, \"frame\": [1, 0]}".to_vec()), Just(b"x,0,1".to_vec()),
                    Just(b"[[[[[[[[[[".to_vec()), Just(b"1e999,nan".to_vec()), Just(Vec::new()),
                    prop::collection::vec(any::<u8>(), 0..40),
                ],
                0..30,
            )
        ) {
            let input = parts.join(&b'\n');
            let names = vec!["x".to_owned()];
            let s = Settings { names: &names, n_features: 2, threshold: 0.5, on_error: OnError::Skip };
            let mut out = Vec::new();
            run(input.as_slice(), &mut out, &mut Counter(0), &s).unwrap();
            let text = String::from_utf8(out).unwrap();
            let lines: Vec<serde_json::Value> = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
            let mut n = 0u64;
            let mut expected = Vec::new();
            for chunk in input.split(|&c| c == b'\n') {
                n += 1;
                if input.is_empty() || (chunk.iter().all(u8::is_ascii_whitespace) && std::str::from_utf8(chunk).is_ok()) {
                    continue;
                }
                if n == 1 && chunk.starts_with(b"sequence") {
                    continue;
                }
                expected.push(n);
            }
            // A final empty chunk after a trailing newline is no line.
            prop_assert_eq!(lines.len(), expected.len(), "{:?}", text);
            for (v, &n) in lines.iter().zip(&expected) {
                prop_assert!(v.get("step").is_some() || v["line"] == n, "{} for line {}", v, n);
            }
        }
    }
}
