//! The ZIP container of `torch.save` (PyTorch >= 1.6): an archive of stored (uncompressed)
//! entries, read through its central directory (the local headers of torch's writer carry no
//! sizes). Zip64 records are understood; compressed entries are refused. Every entry's CRC-32
//! is checked when it is read, so a damaged download is reported, not converted.

use thiserror::Error;

/// Why an archive could not be read.
#[derive(Debug, Error)]
pub enum ZipError {
    /// No end-of-central-directory record: the file is cut short or not a ZIP archive.
    #[error("no ZIP end-of-central-directory record: the file is truncated or not a torch.save archive")]
    NoDirectory,
    /// A record points outside the file.
    #[error("the ZIP {what} reaches past the end of the file (truncated download?)")]
    OutOfBounds {
        /// Which record.
        what: String,
    },
    /// A record's signature is wrong.
    #[error("corrupt ZIP archive: bad {what} signature")]
    BadSignature {
        /// Which record.
        what: &'static str,
    },
    /// A compressed entry (torch.save never compresses).
    #[error("ZIP entry `{name}` is compressed (method {method}); torch.save stores entries uncompressed")]
    Compressed {
        /// Entry name.
        name: String,
        /// Compression method.
        method: u16,
    },
    /// The stored CRC-32 does not match the data.
    #[error("ZIP entry `{name}` is damaged (CRC-32 mismatch); download the checkpoint again")]
    Crc {
        /// Entry name.
        name: String,
    },
}

/// One entry of the central directory.
#[derive(Debug, Clone)]
pub struct Entry {
    /// Path inside the archive.
    pub name: String,
    method: u16,
    crc: u32,
    size: u64,
    local_header: u64,
}

/// A ZIP archive held in memory.
pub struct Archive<'a> {
    data: &'a [u8],
    entries: Vec<Entry>,
}

fn le16(d: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([d[at], d[at + 1]])
}

fn le32(d: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([d[at], d[at + 1], d[at + 2], d[at + 3]])
}

fn le64(d: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(d[at..at + 8].try_into().expect("8 bytes"))
}

/// `data[at..at + len]`, or an error naming `what`.
fn slice(data: &[u8], at: u64, len: u64, what: impl Fn() -> String) -> Result<&[u8], ZipError> {
    let end = at
        .checked_add(len)
        .filter(|&e| e <= data.len() as u64)
        .ok_or_else(|| ZipError::OutOfBounds { what: what() })?;
    Ok(&data[at as usize..end as usize])
}

/// Whether `data` starts like a ZIP archive.
pub fn is_zip(data: &[u8]) -> bool {
    data.starts_with(b"PK\x03\x04")
}

impl<'a> Archive<'a> {
    /// Reads the central directory.
    pub fn open(data: &'a [u8]) -> Result<Self, ZipError> {
        // The end record is 22 bytes plus a comment of at most 65535.
        let lo = data.len().saturating_sub(22 + 65535);
        let eocd = (lo..=data.len().saturating_sub(22))
            .rev()
            .find(|&i| data.len() >= 22 && le32(data, i) == 0x0605_4b50)
            .ok_or(ZipError::NoDirectory)?;
        let mut count = le16(data, eocd + 10) as u64;
        let mut dir_size = le32(data, eocd + 12) as u64;
        let mut dir_offset = le32(data, eocd + 16) as u64;
        if count == 0xffff || dir_size == 0xffff_ffff || dir_offset == 0xffff_ffff {
            // Zip64: a locator just before the end record points at the zip64 end record.
            let loc = eocd.checked_sub(20).ok_or(ZipError::NoDirectory)?;
            if le32(data, loc) != 0x0706_4b50 {
                return Err(ZipError::BadSignature { what: "zip64 end locator" });
            }
            let rec = le64(data, loc + 8);
            let r = slice(data, rec, 56, || "zip64 end record".into())?;
            if le32(r, 0) != 0x0606_4b50 {
                return Err(ZipError::BadSignature { what: "zip64 end record" });
            }
            count = le64(r, 32);
            dir_size = le64(r, 40);
            dir_offset = le64(r, 48);
        }
        let dir = slice(data, dir_offset, dir_size, || "central directory".into())?;
        let mut entries = Vec::new();
        let mut p = 0usize;
        for i in 0..count {
            let what = || format!("central directory entry {i}");
            let h = slice(dir, p as u64, 46, what)?;
            if le32(h, 0) != 0x0201_4b50 {
                return Err(ZipError::BadSignature { what: "central directory entry" });
            }
            let method = le16(h, 10);
            let crc = le32(h, 16);
            let mut size = le32(h, 24) as u64;
            let compressed = le32(h, 20) as u64;
            let (n, e, c) = (le16(h, 28) as u64, le16(h, 30) as u64, le16(h, 32) as u64);
            let mut local_header = le32(h, 42) as u64;
            let name_bytes = slice(dir, p as u64 + 46, n, what)?;
            let name = String::from_utf8_lossy(name_bytes).into_owned();
            let mut extra = slice(dir, p as u64 + 46 + n, e, what)?;
            // Zip64 extended information: the fields that are 0xffffffff above, in order.
            while extra.len() >= 4 {
                let (id, len) = (le16(extra, 0), le16(extra, 2) as usize);
                let body = extra.get(4..4 + len).ok_or_else(|| ZipError::OutOfBounds { what: what() })?;
                if id == 0x0001 {
                    let mut q = 0;
                    let mut next = |field: &mut u64| {
                        if *field == 0xffff_ffff && q + 8 <= body.len() {
                            *field = le64(body, q);
                            q += 8;
                        }
                    };
                    next(&mut size);
                    let mut comp = compressed;
                    next(&mut comp);
                    next(&mut local_header);
                }
                extra = &extra[4 + len..];
            }
            entries.push(Entry { name, method, crc, size, local_header });
            p += 46 + (n + e + c) as usize;
        }
        Ok(Archive { data, entries })
    }

    /// The entries, in directory order.
    pub fn entries(&self) -> &[Entry] {
        &self.entries
    }

    /// The entry called `name`.
    pub fn find(&self, name: &str) -> Option<&Entry> {
        self.entries.iter().find(|e| e.name == name)
    }

    /// The bytes of `entry`, CRC-checked.
    pub fn read(&self, entry: &Entry) -> Result<&'a [u8], ZipError> {
        if entry.method != 0 {
            return Err(ZipError::Compressed { name: entry.name.clone(), method: entry.method });
        }
        let what = || format!("entry `{}`", entry.name);
        let h = slice(self.data, entry.local_header, 30, what)?;
        if le32(h, 0) != 0x0403_4b50 {
            return Err(ZipError::BadSignature { what: "local header" });
        }
        let start = entry.local_header + 30 + le16(h, 26) as u64 + le16(h, 28) as u64;
        let body = slice(self.data, start, entry.size, what)?;
        if crc32(body) != entry.crc {
            return Err(ZipError::Crc { name: entry.name.clone() });
        }
        Ok(body)
    }
}

/// CRC-32 (IEEE 802.3, reflected), as ZIP uses.
pub fn crc32(data: &[u8]) -> u32 {
    static TABLE: std::sync::OnceLock<[[u32; 256]; 8]> = std::sync::OnceLock::new();
    let t = TABLE.get_or_init(|| {
        let mut t = [[0u32; 256]; 8];
        for i in 0..256u32 {
            let mut c = i;
            for _ in 0..8 {
                c = if c & 1 != 0 { 0xedb8_8320 ^ (c >> 1) } else { c >> 1 };
            }
            t[0][i as usize] = c;
        }
        for i in 0..256 {
            for k in 1..8 {
                let prev = t[k - 1][i];
                t[k][i] = (prev >> 8) ^ t[0][(prev & 0xff) as usize];
            }
        }
        t
    });
    // Slicing by 8: a checkpoint is hundreds of megabytes.
    let mut c = !0u32;
    let mut chunks = data.chunks_exact(8);
    for b in &mut chunks {
        let lo = c ^ u32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        c = t[7][(lo & 0xff) as usize]
            ^ t[6][((lo >> 8) & 0xff) as usize]
            ^ t[5][((lo >> 16) & 0xff) as usize]
            ^ t[4][(lo >> 24) as usize]
            ^ t[3][b[4] as usize]
            ^ t[2][b[5] as usize]
            ^ t[1][b[6] as usize]
            ^ t[0][b[7] as usize];
    }
    for &b in chunks.remainder() {
        c = t[0][((c ^ b as u32) & 0xff) as usize] ^ (c >> 8);
    }
    !c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32_of_known_strings() {
        assert_eq!(crc32(b""), 0);
        assert_eq!(crc32(b"123456789"), 0xcbf4_3926);
        assert_eq!(crc32(b"The quick brown fox jumps over the lazy dog"), 0x414f_a339);
    }

    /// A two-entry stored archive as Python's `zipfile` writes it.
    fn sample() -> Vec<u8> {
        let mut out = Vec::new();
        let mut dir = Vec::new();
        for (name, body) in [("a/data.pkl", &b"hello"[..]), ("a/data/0", &b"0123456789"[..])] {
            let off = out.len() as u32;
            let crc = crc32(body);
            let mut local = vec![0x50, 0x4b, 3, 4, 20, 0, 0, 0, 0, 0, 0, 0, 0, 0];
            local.extend(crc.to_le_bytes());
            local.extend((body.len() as u32).to_le_bytes());
            local.extend((body.len() as u32).to_le_bytes());
            local.extend((name.len() as u16).to_le_bytes());
            local.extend(0u16.to_le_bytes());
            out.extend(local);
            out.extend(name.as_bytes());
            out.extend(body);
            let mut c = vec![0x50, 0x4b, 1, 2, 20, 0, 20, 0, 0, 0, 0, 0, 0, 0, 0, 0];
            c.extend(crc.to_le_bytes());
            c.extend((body.len() as u32).to_le_bytes());
            c.extend((body.len() as u32).to_le_bytes());
            c.extend((name.len() as u16).to_le_bytes());
            c.extend([0u8; 12]);
            c.extend(off.to_le_bytes());
            c.extend(name.as_bytes());
            dir.extend(c);
        }
        let dir_off = out.len() as u32;
        out.extend(&dir);
        out.extend([0x50, 0x4b, 5, 6, 0, 0, 0, 0, 2, 0, 2, 0]);
        out.extend((dir.len() as u32).to_le_bytes());
        out.extend(dir_off.to_le_bytes());
        out.extend([0, 0]);
        out
    }

    #[test]
    fn reads_entries_and_checks_crcs() {
        let data = sample();
        let a = Archive::open(&data).unwrap();
        let names: Vec<&str> = a.entries().iter().map(|e| e.name.as_str()).collect();
        assert_eq!(names, ["a/data.pkl", "a/data/0"]);
        assert_eq!(a.read(a.find("a/data/0").unwrap()).unwrap(), b"0123456789");
        let mut bad = data.clone();
        let at = bad.windows(5).position(|w| w == b"hello").unwrap();
        bad[at] = b'j';
        let a = Archive::open(&bad).unwrap();
        assert!(matches!(a.read(a.find("a/data.pkl").unwrap()), Err(ZipError::Crc { .. })));
    }

    #[test]
    fn every_truncation_is_an_error() {
        let data = sample();
        for cut in 0..data.len() {
            let ok = Archive::open(&data[..cut])
                .and_then(|a| a.entries().iter().map(|e| a.read(e).map(|_| ())).collect::<Result<Vec<_>, _>>());
            assert!(ok.is_err(), "cut at {cut} read without error");
        }
    }
}
