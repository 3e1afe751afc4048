//! Streaming XML helpers shared by the network, polygon and FCD readers: a quick-xml reader that
//! knows its line number, and attribute accessors whose errors name the file, line and attribute.
//!
//! Every file may be gzip-compressed (SUMO reads and writes `.net.xml.gz`, `.xml.gz` outputs):
//! a file that starts with the gzip magic is decompressed while it is streamed (flate2), whatever
//! its name. Lines and bytes in errors then count in the decompressed text.

use std::fs::File;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};

use flate2::bufread::MultiGzDecoder;
use quick_xml::events::BytesStart;
use quick_xml::Reader;

use super::SumoError;

/// A `BufRead` that counts the newlines quick-xml has consumed, so errors can name a line.
pub(crate) struct LineCounting<R> {
    inner: R,
    newlines: u64,
}

impl<R: BufRead> Read for LineCounting<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.newlines += buf[..n].iter().filter(|&&b| b == b'\n').count() as u64;
        Ok(n)
    }
}

impl<R: BufRead> BufRead for LineCounting<R> {
    fn fill_buf(&mut self) -> std::io::Result<&[u8]> {
        self.inner.fill_buf()
    }

    fn consume(&mut self, amt: usize) {
        if let Ok(buf) = self.inner.fill_buf() {
            let n = amt.min(buf.len());
            self.newlines += buf[..n].iter().filter(|&&b| b == b'\n').count() as u64;
        }
        self.inner.consume(amt);
    }
}

/// The bytes of a file, decompressed if it was gzip-compressed.
type Source = Box<dyn BufRead + Send>;

/// A streamed XML file with its path, for error messages.
pub(crate) struct XmlFile {
    /// The quick-xml reader.
    pub reader: Reader<LineCounting<Source>>,
    /// The file's path.
    pub path: PathBuf,
    /// Line of the last element handed out, 1-based.
    pub element_line: u64,
}

impl XmlFile {
    /// Open `path` for streaming (64 KiB buffers; the file is never loaded whole), decompressing
    /// it on the way when it starts with the gzip magic (`1f 8b`).
    pub fn open(path: &Path) -> Result<Self, SumoError> {
        let file = File::open(path).map_err(|source| SumoError::File {
            path: path.to_path_buf(),
            source,
        })?;
        let mut raw = BufReader::with_capacity(1 << 16, file);
        let head = raw.fill_buf().map_err(|source| SumoError::File {
            path: path.to_path_buf(),
            source,
        })?;
        let inner: Source = if head.starts_with(&[0x1f, 0x8b]) {
            Box::new(BufReader::with_capacity(1 << 16, MultiGzDecoder::new(raw)))
        } else {
            Box::new(raw)
        };
        let counting = LineCounting { inner, newlines: 0 };
        let mut reader = Reader::from_reader(counting);
        reader.config_mut().trim_text(true);
        Ok(XmlFile {
            reader,
            path: path.to_path_buf(),
            element_line: 1,
        })
    }

    /// The 1-based line the reader has reached.
    pub fn line(&self) -> u64 {
        self.reader.get_ref().newlines + 1
    }

    /// The next XML event (borrowing `buf`), with the line of the element it starts recorded
    /// for error messages; a parse failure is an error at the position quick-xml reports.
    pub fn next_event<'b>(
        &mut self,
        buf: &'b mut Vec<u8>,
    ) -> Result<quick_xml::events::Event<'b>, SumoError> {
        let event = self
            .reader
            .read_event_into(buf)
            .map_err(|e| self.parse_error(e))?;
        self.mark_element();
        Ok(event)
    }

    /// Record the current line as the line of the element just read.
    pub fn mark_element(&mut self) {
        self.element_line = self.line();
    }

    /// An error at the last element read.
    pub fn error(&self, detail: impl Into<String>) -> SumoError {
        SumoError::Xml {
            path: self.path.clone(),
            line: self.element_line,
            byte: self.reader.buffer_position(),
            detail: detail.into(),
        }
    }

    /// The error for a quick-xml parse failure, at the position quick-xml reports; a failed read
    /// (a corrupt or truncated gzip stream among them) is an error reading the file.
    pub fn parse_error(&self, e: quick_xml::Error) -> SumoError {
        if let quick_xml::Error::Io(io) = &e {
            return SumoError::File {
                path: self.path.clone(),
                source: std::io::Error::new(io.kind(), io.to_string()),
            };
        }
        SumoError::Xml {
            path: self.path.clone(),
            line: self.line(),
            byte: self.reader.error_position(),
            detail: format!("not well-formed XML: {e}"),
        }
    }
}

/// The attributes of one element, decoded once.
pub(crate) struct Attrs {
    /// Element name.
    pub element: String,
    pairs: Vec<(String, String)>,
}

impl Attrs {
    /// Decode every attribute of `e`.
    pub fn of(e: &BytesStart<'_>, file: &XmlFile) -> Result<Self, SumoError> {
        let element = String::from_utf8_lossy(e.name().as_ref()).into_owned();
        let mut pairs = Vec::new();
        for attr in e.attributes() {
            let attr =
                attr.map_err(|err| file.error(format!("<{element}>: bad attribute: {err}")))?;
            let key = String::from_utf8_lossy(attr.key.as_ref()).into_owned();
            let value = attr
                .unescape_value()
                .map_err(|err| file.error(format!("<{element} {key}>: bad value: {err}")))?
                .into_owned();
            pairs.push((key, value));
        }
        Ok(Attrs { element, pairs })
    }

    /// The attribute `key`, if present.
    pub fn get(&self, key: &str) -> Option<&str> {
        self.pairs
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }

    /// The attribute `key`, required.
    pub fn req(&self, key: &str, file: &XmlFile) -> Result<&str, SumoError> {
        self.get(key)
            .ok_or_else(|| file.error(format!("<{}> lacks the attribute `{key}`", self.element)))
    }

    /// The attribute `key` as a finite number, required.
    pub fn num(&self, key: &str, file: &XmlFile) -> Result<f64, SumoError> {
        let raw = self.req(key, file)?;
        parse_number(raw).ok_or_else(|| {
            file.error(format!(
                "<{} {key}=\"{raw}\">: not a finite number",
                self.element
            ))
        })
    }

    /// The attribute `key` as a finite number, if present.
    pub fn num_opt(&self, key: &str, file: &XmlFile) -> Result<Option<f64>, SumoError> {
        match self.get(key) {
            None => Ok(None),
            Some(_) => self.num(key, file).map(Some),
        }
    }

    /// The attribute `key` as a SUMO shape (`x,y x,y …`), required, at least `min_points` long.
    pub fn shape(
        &self,
        key: &str,
        min_points: usize,
        file: &XmlFile,
    ) -> Result<Vec<(f64, f64)>, SumoError> {
        let raw = self.req(key, file)?;
        let bad = |what: &str| {
            file.error(format!(
                "<{} {key}=\"{}\">: {what}",
                self.element,
                truncate(raw, 60)
            ))
        };
        let mut points = Vec::new();
        for pair in raw.split_whitespace() {
            let mut it = pair.split(',');
            let x = it.next().and_then(parse_number);
            let y = it.next().and_then(parse_number);
            match (x, y) {
                // A third component (z) is allowed and ignored.
                (Some(x), Some(y)) => points.push((x, y)),
                _ => return Err(bad(&format!("`{pair}` is not an `x,y` pair of numbers"))),
            }
        }
        if points.len() < min_points {
            return Err(bad(&format!(
                "needs at least {min_points} points, has {}",
                points.len()
            )));
        }
        Ok(points)
    }
}

/// A finite `f64`, or `None`.
pub(crate) fn parse_number(raw: &str) -> Option<f64> {
    raw.trim().parse::<f64>().ok().filter(|v| v.is_finite())
}

fn truncate(s: &str, n: usize) -> String {
    if s.chars().count() <= n {
        s.to_string()
    } else {
        format!("{}…", s.chars().take(n).collect::<String>())
    }
}
