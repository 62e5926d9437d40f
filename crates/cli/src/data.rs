//! The data CSV: `sequence,step,f0..f{F-1}[,label columns]`, streamed one
//! sequence at a time: 0/1 features for the Bernoulli and task models, or
//! real values with empty cells for missing ones.

use std::collections::HashSet;
use std::fmt;
use std::io::Read;

use hmm_core::{Recording, Sequence};

/// A bad-input error: which file, which line, what is wrong (exit code 2).
#[derive(Debug)]
pub struct InputError {
    pub path: String,
    pub line: Option<u64>,
    pub message: String,
}

impl fmt::Display for InputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(l) => write!(f, "{}:{}: {}", self.path, l, self.message),
            None => write!(f, "{}: {}", self.path, self.message),
        }
    }
}

impl std::error::Error for InputError {}

pub fn input_error(path: &str, line: Option<u64>, message: impl Into<String>) -> anyhow::Error {
    InputError { path: path.to_owned(), line, message: message.into() }.into()
}

/// One sequence read from a data file.
pub struct Record {
    pub id: String,
    pub seq: Sequence,
    /// One row per frame, one flag per label column.
    pub labels: Vec<Vec<bool>>,
}

/// One sequence of real values read from a data file.
pub struct RealRecord {
    pub id: String,
    pub rec: Recording,
    /// One row per frame, one flag per label column.
    pub labels: Vec<Vec<bool>>,
}

/// Streams the sequences of a data file; rows of a sequence must be
/// contiguous and their steps 0, 1, 2, ...
pub struct DataReader<R: Read> {
    path: String,
    rows: csv::StringRecordsIntoIter<R>,
    pub n_features: usize,
    pub label_names: Vec<String>,
    seen: HashSet<String>,
    pending: Option<(u64, csv::StringRecord)>,
    any: bool,
}

impl<R: Read> DataReader<R> {
    pub fn new(reader: R, path: &str) -> anyhow::Result<Self> {
        let mut rdr = csv::ReaderBuilder::new().has_headers(true).flexible(false).from_reader(reader);
        let headers = rdr.headers().map_err(|e| csv_error(path, &e))?.clone();
        if headers.is_empty() || (headers.len() == 1 && headers[0].is_empty()) {
            return Err(input_error(path, None, "the file is empty (expected a header `sequence,step,f0,...`)"));
        }
        if headers.len() < 3 || &headers[0] != "sequence" || &headers[1] != "step" {
            return Err(input_error(path, Some(1), "the header must start with `sequence,step,f0`"));
        }
        let mut n_features = 0;
        while 2 + n_features < headers.len() && headers[2 + n_features] == *format!("f{n_features}") {
            n_features += 1;
        }
        if n_features == 0 {
            return Err(input_error(
                path,
                Some(1),
                format!("column 3 is `{}`, expected the first feature column `f0`", &headers[2]),
            ));
        }
        let label_names: Vec<String> = headers.iter().skip(2 + n_features).map(str::to_owned).collect();
        let mut names = HashSet::new();
        for n in &label_names {
            if n.is_empty() || !names.insert(n.as_str()) {
                return Err(input_error(path, Some(1), format!("label column `{n}` is empty or repeated")));
            }
            if n.starts_with('f') && n[1..].parse::<usize>().is_ok() {
                return Err(input_error(
                    path,
                    Some(1),
                    format!("feature column `{n}` is out of order (expected f{n_features})"),
                ));
            }
        }
        Ok(Self {
            path: path.to_owned(),
            rows: rdr.into_records(),
            n_features,
            label_names,
            seen: HashSet::new(),
            pending: None,
            any: false,
        })
    }

    fn next_row(&mut self) -> anyhow::Result<Option<(u64, csv::StringRecord)>> {
        if let Some(p) = self.pending.take() {
            return Ok(Some(p));
        }
        match self.rows.next() {
            None => Ok(None),
            Some(Err(e)) => Err(csv_error(&self.path, &e)),
            Some(Ok(r)) => {
                let line = r.position().map_or(0, |p| p.line());
                Ok(Some((line, r)))
            }
        }
    }

    /// The next sequence, or `None` at the end of the file.
    pub fn next_sequence(&mut self) -> anyhow::Result<Option<Record>> {
        let path = self.path.clone();
        let Some((id, frames, labels, line)) = self.next_rows(|line, v, column| bit(&path, line, v, column))? else {
            return Ok(None);
        };
        let seq =
            Sequence::new(self.n_features, frames).map_err(|e| input_error(&self.path, Some(line), e.to_string()))?;
        Ok(Some(Record { id, seq, labels }))
    }

    /// The next sequence of real values (an empty cell is a missing value,
    /// `NaN`), or `None` at the end of the file.
    pub fn next_recording(&mut self) -> anyhow::Result<Option<RealRecord>> {
        let path = self.path.clone();
        let Some((id, values, labels, line)) = self.next_rows(|line, v, column| real(&path, line, v, column))? else {
            return Ok(None);
        };
        let rec =
            Recording::new(self.n_features, values).map_err(|e| input_error(&self.path, Some(line), e.to_string()))?;
        Ok(Some(RealRecord { id, rec, labels }))
    }

    /// The rows of the next sequence: its id, every feature cell parsed by
    /// `cell(line, text, column)`, its label rows, and its first line.
    #[allow(clippy::type_complexity)]
    fn next_rows<T>(
        &mut self,
        cell: impl Fn(u64, &str, &str) -> anyhow::Result<T>,
    ) -> anyhow::Result<Option<(String, Vec<T>, Vec<Vec<bool>>, u64)>> {
        let Some((line, first)) = self.next_row()? else {
            if !self.any {
                return Err(input_error(&self.path, None, "no data rows after the header"));
            }
            return Ok(None);
        };
        self.any = true;
        let id = first[0].to_owned();
        if !self.seen.insert(id.clone()) {
            return Err(input_error(
                &self.path,
                Some(line),
                format!("sequence `{id}` appears again; rows of a sequence must be contiguous"),
            ));
        }
        let f = self.n_features;
        let first_line = line;
        let mut frames = Vec::new();
        let mut labels = Vec::new();
        let mut row = Some((line, first));
        let mut expected_step = 0u64;
        while let Some((line, r)) = row.take() {
            if r[0] != *id {
                self.pending = Some((line, r));
                break;
            }
            let step: u64 = r[1]
                .trim()
                .parse()
                .map_err(|_| input_error(&self.path, Some(line), format!("step `{}` is not a whole number", &r[1])))?;
            if step != expected_step {
                return Err(input_error(
                    &self.path,
                    Some(line),
                    format!("step {step} of sequence `{id}` is out of order (expected {expected_step})"),
                ));
            }
            expected_step += 1;
            for j in 0..f {
                frames.push(cell(line, &r[2 + j], &format!("f{j}"))?);
            }
            let mut l = Vec::with_capacity(self.label_names.len());
            for (u, name) in self.label_names.iter().enumerate() {
                l.push(bit(&self.path, line, &r[2 + f + u], name)? == 1);
            }
            labels.push(l);
            row = self.next_row()?;
        }
        Ok(Some((id, frames, labels, first_line)))
    }
}

/// A real value: a finite number, or an empty cell for a missing one.
fn real(path: &str, line: u64, v: &str, column: &str) -> anyhow::Result<f64> {
    let t = v.trim();
    if t.is_empty() {
        return Ok(f64::NAN);
    }
    match t.parse::<f64>() {
        Ok(x) if x.is_finite() => Ok(x),
        _ => Err(input_error(
            path,
            Some(line),
            format!(
                "value `{t}` in column `{column}` is not a finite number (leave the cell empty for a missing value)"
            ),
        )),
    }
}

fn bit(path: &str, line: u64, v: &str, column: &str) -> anyhow::Result<u8> {
    match v.trim() {
        "0" => Ok(0),
        "1" => Ok(1),
        other => Err(input_error(path, Some(line), format!("value `{other}` in column `{column}` is not 0 or 1"))),
    }
}

fn csv_error(path: &str, e: &csv::Error) -> anyhow::Error {
    let line = e.position().map(csv::Position::line);
    let message = match e.kind() {
        csv::ErrorKind::UnequalLengths { expected_len, len, .. } => {
            format!("{len} fields, but the header has {expected_len}")
        }
        _ => e.to_string(),
    };
    input_error(path, line, message)
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;
    use proptest::test_runner::{Config, RngSeed};

    use super::DataReader;

    const VALID: &str = "sequence,step,f0,f1,f2,hold,clean_up\na,0,0,1,0,0,0\na,1,1,1,0,1,0\na,2,0,0,1,0,1\n\
                         b,0,1,0,0,0,0\nb,1,0,1,1,1,0\n";

    /// Reads every sequence of `bytes`: a typed error or whole sequences,
    /// never a panic; what is read matches the header.
    fn read(bytes: &[u8]) -> Result<usize, String> {
        let mut r = DataReader::new(bytes, "fuzz.csv").map_err(|e| e.to_string())?;
        let mut n = 0;
        while let Some(rec) = r.next_sequence().map_err(|e| e.to_string())? {
            assert_eq!(rec.seq.n_features(), r.n_features);
            assert_eq!(rec.labels.len(), rec.seq.len());
            assert!(rec.labels.iter().all(|l| l.len() == r.label_names.len()));
            n += 1;
        }
        Ok(n)
    }

    proptest! {
        #![proptest_config(Config { cases: 512, rng_seed: RngSeed::Fixed(0xc5f), failure_persistence: None, ..Config::default() })]

        #[test]
        fn arbitrary_bytes_give_an_error_or_sequences(b in prop::collection::vec(any::<u8>(), 0..400)) {
            let _ = read(&b);
        }

        #[test]
        fn mutated_files_give_an_error_or_sequences(
            cut in 0usize..200,
            at in 0usize..200,
            byte in prop::sample::select(b"01,\n\r\"x9 -\xff".to_vec()),
            dup in any::<bool>(),
        ) {
            let mut b = VALID.as_bytes().to_vec();
            let at = at % b.len();
            b[at] = byte;
            if dup {
                let line = b"a,0,0,1,0,0,0\n";
                b.extend_from_slice(line);
            }
            b.truncate(b.len() - cut.min(b.len()));
            if let Err(e) = read(&b) {
                prop_assert!(e.starts_with("fuzz.csv"), "{e}");
            }
        }
    }

    #[test]
    fn the_valid_file_reads() {
        assert_eq!(read(VALID.as_bytes()), Ok(2));
    }

    /// A row with too few fields is named with its line and both counts.
    #[test]
    fn a_short_row_names_its_line_and_counts() {
        let mut r = DataReader::new(&b"sequence,step,f0,f1\na,0,1,0\na,1\n"[..], "s.csv").unwrap();
        let Err(e) = r.next_sequence() else { panic!("a short row was read") };
        assert_eq!(e.to_string(), "s.csv:3: 2 fields, but the header has 4");
    }

    /// VALID's values, read off the text by hand.
    #[test]
    fn the_valid_file_reads_its_values() {
        let mut r = DataReader::new(VALID.as_bytes(), "v.csv").unwrap();
        assert_eq!((r.n_features, r.label_names.clone()), (3, vec!["hold".to_owned(), "clean_up".to_owned()]));
        let a = r.next_sequence().unwrap().unwrap();
        assert_eq!(a.id, "a");
        let frames: Vec<Vec<u8>> = (0..a.seq.len()).map(|t| a.seq.frame(t).to_vec()).collect();
        assert_eq!(frames, [[0, 1, 0], [1, 1, 0], [0, 0, 1]]);
        assert_eq!(a.labels, [[false, false], [true, false], [false, true]]);
        let b = r.next_sequence().unwrap().unwrap();
        assert_eq!((b.id.as_str(), b.seq.len()), ("b", 2));
        assert_eq!(b.seq.frame(1), [0, 1, 1]);
        assert_eq!(b.labels, [[false, false], [true, false]]);
        assert!(r.next_sequence().unwrap().is_none());
    }
}
