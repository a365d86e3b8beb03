//! Atomic output files: write to a temporary file beside the target, then rename (the
//! `tempfile` crate's named temporary file, as the bench's truth cache does).

use std::fs::{self, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

/// Writes `path` atomically: `write` fills a temporary file in the same directory, which is
/// flushed, synced and renamed over `path` only when `write` succeeds. On any error the
/// temporary file is removed and `path` is left as it was.
///
/// What `path` names is kept: a symbolic link is followed and the file it points to replaced
/// (the link stays a link); a path that is not a regular file (`/dev/null`, `/dev/stdout`, a
/// named pipe) is written in place, since renaming over it would replace the device or pipe
/// with a file (there is nothing to keep atomic there; a failed write is still an error). A
/// replaced file keeps its permissions; a new one gets the usual ones (read and write for
/// all, less the process's umask), not the temporary file's owner-only mode.
pub fn write_atomic<F>(path: &Path, write: F) -> Result<()>
where
    F: FnOnce(&mut dyn Write) -> Result<()>,
{
    stage(path, write)?.commit()
}

/// One output of [`write_all_atomic`]: its path and what fills it.
pub type Output<'a> = (&'a Path, Box<dyn FnOnce(&mut dyn Write) -> Result<()> + 'a>);

/// Writes several files as [`write_atomic`] does, all or none: every file is written and
/// synced to its temporary file before the first is renamed into place, so a failure in any
/// (an encoder's error, a missing directory, a full disk) leaves every path as it was. Two
/// outputs naming the same file (also through a link) are refused before anything is written.
pub fn write_all_atomic(outputs: Vec<Output<'_>>) -> Result<()> {
    check_distinct(&outputs.iter().map(|(p, _)| *p).collect::<Vec<_>>())?;
    let staged = outputs
        .into_iter()
        .map(|(path, write)| stage(path, write))
        .collect::<Result<Vec<_>>>()?;
    for s in staged {
        s.commit()?;
    }
    Ok(())
}

/// Refuses output paths of which two name the same file (also through a link or by another
/// spelling, `./a` beside `a`): a command checks this before its work, and
/// [`write_all_atomic`] again before it writes.
pub fn check_distinct(paths: &[&Path]) -> Result<()> {
    let targets = paths
        .iter()
        .map(|path| {
            let target = resolve(path)?;
            // Compared by the directory's canonical form where it exists.
            Ok(fs::canonicalize(dir_of(&target))
                .map(|d| d.join(target.file_name().unwrap_or_default()))
                .unwrap_or(target))
        })
        .collect::<Result<Vec<_>>>()?;
    for (i, a) in targets.iter().enumerate() {
        if let Some(j) = targets[..i].iter().position(|b| b == a) {
            anyhow::bail!(
                "{} and {} are the same file: each output needs its own",
                paths[j].display(),
                paths[i].display()
            );
        }
    }
    Ok(())
}

/// Refuses, before a long command's work, outputs it could not write at its end: two that
/// name one file ([`check_distinct`]), one that is a directory, one whose directory does not
/// exist or is not a directory. A check, not a promise: the write itself can still fail (a
/// full disk, a directory made read-only meanwhile), and then leaves every path as it was.
pub fn check_outputs(paths: &[&Path]) -> Result<()> {
    check_distinct(paths)?;
    for path in paths {
        let target = resolve(path)?;
        if fs::metadata(&target).is_ok_and(|m| m.is_dir()) {
            anyhow::bail!("output path {} is a directory", path.display());
        }
        let dir = dir_of(&target);
        match fs::metadata(dir) {
            Ok(m) if m.is_dir() => {}
            Ok(_) => anyhow::bail!(
                "output path {}: {} is not a directory",
                path.display(),
                dir.display()
            ),
            Err(e) => anyhow::bail!(
                "output path {}: its directory {}: {e}",
                path.display(),
                dir.display()
            ),
        }
    }
    Ok(())
}

/// Refuses an output that is one of the command's inputs (also through a link, another
/// spelling or a hard link): written, it would replace what the command read, and a failed
/// or mistaken run would lose it. A device or pipe as output (`/dev/stdout`) replaces
/// nothing and passes.
pub fn check_not_inputs(outputs: &[&Path], inputs: &[&Path]) -> Result<()> {
    for out in outputs {
        let Ok(out_meta) = fs::metadata(out) else {
            // Not there yet: it cannot be an input that was read.
            continue;
        };
        if !out_meta.is_file() {
            continue;
        }
        for input in inputs {
            let Ok(in_meta) = fs::metadata(input) else {
                continue;
            };
            if same_file(&out_meta, &in_meta, out, input) {
                anyhow::bail!(
                    "output {} is the input {}: writing it would replace what was read; \
                     give the output another path",
                    out.display(),
                    input.display()
                );
            }
        }
    }
    Ok(())
}

/// Whether two existing paths are one file: the same device and inode where the system has
/// them, the same canonical path elsewhere.
fn same_file(a: &fs::Metadata, b: &fs::Metadata, pa: &Path, pb: &Path) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        let _ = (pa, pb);
        a.dev() == b.dev() && a.ino() == b.ino()
    }
    #[cfg(not(unix))]
    {
        let _ = (a, b);
        matches!(
            (fs::canonicalize(pa), fs::canonicalize(pb)),
            (Ok(x), Ok(y)) if x == y
        )
    }
}

/// A file written but not yet in place.
enum Staged {
    /// A temporary file to be renamed over `target` (what `path` resolves to).
    Temp {
        tmp: tempfile::NamedTempFile,
        target: PathBuf,
        path: PathBuf,
    },
    /// A device or pipe, written in place already.
    Written,
}

impl Staged {
    /// Renames the temporary file into place.
    fn commit(self) -> Result<()> {
        match self {
            Staged::Temp { tmp, target, path } => {
                tmp.persist(&target).map_err(|e| e.error).with_context(|| {
                    format!("cannot rename the temporary file over {}", path.display())
                })?;
                Ok(())
            }
            Staged::Written => Ok(()),
        }
    }
}

/// Writes `path`'s content to a temporary file beside what it resolves to, flushed and synced
/// (or, for a device or pipe, in place).
fn stage<F>(path: &Path, write: F) -> Result<Staged>
where
    F: FnOnce(&mut dyn Write) -> Result<()>,
{
    // What the path opens, as the system follows it: a link into `/proc/self/fd` names an
    // open pipe (`/dev/stdout` in a pipeline ends at `pipe:[N]`), which no textual resolution
    // of the link can reach, so a device or pipe is recognised and written through the path
    // itself before the links are followed by name.
    if let Ok(meta) = fs::metadata(path) {
        if meta.is_dir() {
            anyhow::bail!("output path {} is a directory", path.display());
        }
        if !meta.is_file() {
            write_in_place(path, path, write)?;
            return Ok(Staged::Written);
        }
    }
    let target = resolve(path)?;
    let existing = fs::metadata(&target).ok();
    if let Some(meta) = &existing
        && meta.is_dir()
    {
        anyhow::bail!("output path {} is a directory", path.display());
    }
    let dir = dir_of(&target);
    let file_name = target
        .file_name()
        .with_context(|| format!("output path {} has no file name", path.display()))?;
    let prefix = format!(".{}.", file_name.to_string_lossy());
    let mut builder = tempfile::Builder::new();
    builder.prefix(&prefix).suffix(".tmp");
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        // The mode a newly created file asks for; the system takes the umask off it.
        builder.permissions(fs::Permissions::from_mode(0o666));
    }
    // Dropped on any error below, the temporary file is removed.
    let tmp = builder
        .tempfile_in(dir)
        .with_context(|| format!("cannot create a temporary file in {}", dir.display()))?;
    if let Some(meta) = &existing {
        tmp.as_file()
            .set_permissions(meta.permissions())
            .with_context(|| format!("cannot keep the permissions of {}", path.display()))?;
    }
    let mut out = BufWriter::new(tmp);
    write(&mut out).with_context(|| format!("cannot write {}", path.display()))?;
    // The buffer's last flush is checked here: dropping it would discard a failed write and
    // rename a truncated file into place.
    let tmp = out
        .into_inner()
        .map_err(|e| e.into_error())
        .with_context(|| format!("cannot write {}", path.display()))?;
    tmp.as_file()
        .sync_all()
        .with_context(|| format!("cannot sync the temporary file for {}", path.display()))?;
    Ok(Staged::Temp {
        tmp,
        target,
        path: path.to_path_buf(),
    })
}

/// The file `path` stands for: itself, or what its chain of symbolic links ends at (which
/// need not exist yet; a link to a missing file in a missing directory fails at creation).
fn resolve(path: &Path) -> Result<PathBuf> {
    let mut target = path.to_path_buf();
    // As the system does, give up on a chain of more than 40 links (a loop).
    for _ in 0..40 {
        match fs::symlink_metadata(&target) {
            Ok(meta) if meta.file_type().is_symlink() => {
                let link = fs::read_link(&target)
                    .with_context(|| format!("cannot read the link {}", target.display()))?;
                target = match target.parent() {
                    Some(dir) if link.is_relative() => dir.join(link),
                    _ => link,
                };
            }
            _ => return Ok(target),
        }
    }
    anyhow::bail!(
        "output path {} is a chain of more than 40 symbolic links (a loop?)",
        path.display()
    )
}

/// The directory a file `target` is in (`.` for a bare file name).
fn dir_of(target: &Path) -> &Path {
    match target.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

/// Writes to a path that is not a regular file (a device or a pipe) directly.
fn write_in_place<F>(path: &Path, target: &Path, write: F) -> Result<()>
where
    F: FnOnce(&mut dyn Write) -> Result<()>,
{
    let file = OpenOptions::new()
        .write(true)
        .open(target)
        .with_context(|| format!("cannot open {} for writing", path.display()))?;
    let mut out = BufWriter::new(file);
    write(&mut out).with_context(|| format!("cannot write {}", path.display()))?;
    out.into_inner()
        .map_err(|e| e.into_error())
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::fs;

    #[test]
    fn failed_write_leaves_nothing_behind() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.json");
        let err = write_atomic(&path, |w| {
            w.write_all(b"partial")?;
            anyhow::bail!("encoder failed")
        });
        assert!(err.is_err());
        assert!(!path.exists());
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 0);
    }

    #[test]
    fn a_write_that_fails_on_the_way_names_the_file() {
        // What an encoder writing past the buffer meets on a full disk: the error names
        // the output, not only what was being written.
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.json");
        let err = write_atomic(&path, |_| {
            Err(std::io::Error::from(std::io::ErrorKind::StorageFull).into())
        })
        .unwrap_err();
        let err = format!("{err:#}");
        assert!(err.contains("out.json"), "{err}");
        #[cfg(target_os = "linux")]
        {
            let full = Path::new("/dev/full");
            let err = write_atomic(full, |w| {
                w.write_all(&[b' '; 64 * 1024])?;
                Ok(())
            })
            .unwrap_err();
            let err = format!("{err:#}");
            assert!(err.contains("/dev/full"), "{err}");
        }
    }

    #[test]
    fn successful_write_replaces_target() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.json");
        fs::write(&path, b"old").unwrap();
        write_atomic(&path, |w| {
            w.write_all(b"new")?;
            Ok(())
        })
        .unwrap();
        assert_eq!(fs::read(&path).unwrap(), b"new");
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[cfg(unix)]
    #[test]
    fn a_link_stays_a_link_and_its_file_is_replaced() {
        let dir = tempfile::tempdir().unwrap();
        let real = dir.path().join("real.json");
        let link = dir.path().join("link.json");
        fs::write(&real, b"old").unwrap();
        std::os::unix::fs::symlink("real.json", &link).unwrap();
        write_atomic(&link, |w| Ok(w.write_all(b"new")?)).unwrap();
        assert!(
            fs::symlink_metadata(&link)
                .unwrap()
                .file_type()
                .is_symlink()
        );
        assert_eq!(fs::read(&real).unwrap(), b"new");
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 2);
    }

    #[cfg(unix)]
    #[test]
    fn permissions_are_kept_or_the_usual_ones() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let old = dir.path().join("old.json");
        fs::write(&old, b"old").unwrap();
        fs::set_permissions(&old, fs::Permissions::from_mode(0o640)).unwrap();
        write_atomic(&old, |w| Ok(w.write_all(b"new")?)).unwrap();
        assert_eq!(
            fs::metadata(&old).unwrap().permissions().mode() & 0o777,
            0o640
        );
        // A new file gets the mode any new file gets (as `fs::write` makes one, under the same
        // umask), not the temporary file's owner-only one.
        let reference = dir.path().join("reference");
        fs::write(&reference, b"").unwrap();
        let new = dir.path().join("new.json");
        write_atomic(&new, |w| Ok(w.write_all(b"new")?)).unwrap();
        let mode = |p: &Path| fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&new), mode(&reference));
    }

    #[cfg(unix)]
    #[test]
    fn a_device_is_written_in_place_not_replaced() {
        use std::os::unix::fs::FileTypeExt;
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("pipe");
        // A named pipe stands for any path that is not a regular file.
        let status = std::process::Command::new("mkfifo").arg(&fifo).status();
        if !status.is_ok_and(|s| s.success()) {
            eprintln!("SKIPPED (not run): mkfifo is not available");
            return;
        }
        let reader = {
            let fifo = fifo.clone();
            std::thread::spawn(move || fs::read(&fifo).unwrap())
        };
        write_atomic(&fifo, |w| Ok(w.write_all(b"through the pipe")?)).unwrap();
        assert_eq!(reader.join().unwrap(), b"through the pipe");
        assert!(fs::symlink_metadata(&fifo).unwrap().file_type().is_fifo());
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn an_output_that_is_an_input_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let (input, other) = (dir.path().join("scene.json"), dir.path().join("out.json"));
        fs::write(&input, b"read").unwrap();
        // Not there yet, or another file: passes.
        check_not_inputs(&[&other], &[&input]).unwrap();
        fs::write(&other, b"old output").unwrap();
        check_not_inputs(&[&other], &[&input]).unwrap();
        // The same file by another spelling, by a link and by a hard link: refused.
        let spelled = dir.path().join(".").join("scene.json");
        let err = check_not_inputs(&[&other, &spelled], &[&input])
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("is the input") && err.contains("scene.json"),
            "{err}"
        );
        #[cfg(unix)]
        {
            let link = dir.path().join("link.json");
            std::os::unix::fs::symlink(&input, &link).unwrap();
            assert!(check_not_inputs(&[&link], &[&input]).is_err());
            let hard = dir.path().join("hard.json");
            fs::hard_link(&input, &hard).unwrap();
            assert!(check_not_inputs(&[&hard], &[&input]).is_err());
            // A device replaces nothing.
            check_not_inputs(&[Path::new("/dev/null")], &[Path::new("/dev/null")]).unwrap();
        }
        assert_eq!(fs::read(&input).unwrap(), b"read");
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn a_pipe_named_through_proc_self_fd_is_written_in_place() {
        // `/dev/stdout` in a pipeline is a link to `/proc/self/fd/1`, itself a link to
        // `pipe:[N]`: the same as naming a pipe's descriptor here.
        use std::io::Read;
        use std::os::fd::AsRawFd;
        let (mut reader, writer) = std::io::pipe().unwrap();
        let path = PathBuf::from(format!("/proc/self/fd/{}", writer.as_raw_fd()));
        write_atomic(&path, |w| {
            w.write_all(b"through the pipe")?;
            Ok(())
        })
        .unwrap();
        drop(writer);
        let mut got = String::new();
        reader.read_to_string(&mut got).unwrap();
        assert_eq!(got, "through the pipe");
    }

    #[test]
    fn a_directory_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let err = write_atomic(dir.path(), |w| Ok(w.write_all(b"x")?)).unwrap_err();
        assert!(err.to_string().contains("is a directory"), "{err}");
    }

    #[test]
    fn several_outputs_are_written_all_or_none() {
        let dir = tempfile::tempdir().unwrap();
        let a = dir.path().join("a.json");
        let b = dir.path().join("b.json");
        fs::write(&a, b"old a").unwrap();
        // The second output's directory is missing: the first is not written either.
        let missing = dir.path().join("nope").join("c.json");
        let err = write_all_atomic(vec![
            (
                a.as_path(),
                Box::new(|w: &mut dyn Write| Ok(w.write_all(b"new a")?)),
            ),
            (
                missing.as_path(),
                Box::new(|w: &mut dyn Write| Ok(w.write_all(b"c")?)),
            ),
        ])
        .unwrap_err();
        assert!(err.to_string().contains("temporary file"), "{err}");
        assert_eq!(fs::read(&a).unwrap(), b"old a");
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1);
        // The same file twice, by another spelling, is refused before anything is written.
        let again = dir.path().join(".").join("a.json");
        let err = write_all_atomic(vec![
            (
                a.as_path(),
                Box::new(|w: &mut dyn Write| Ok(w.write_all(b"1")?)),
            ),
            (
                again.as_path(),
                Box::new(|w: &mut dyn Write| Ok(w.write_all(b"2")?)),
            ),
        ])
        .unwrap_err();
        assert!(err.to_string().contains("same file"), "{err}");
        assert_eq!(fs::read(&a).unwrap(), b"old a");
        write_all_atomic(vec![
            (
                a.as_path(),
                Box::new(|w: &mut dyn Write| Ok(w.write_all(b"new a")?)),
            ),
            (
                b.as_path(),
                Box::new(|w: &mut dyn Write| Ok(w.write_all(b"new b")?)),
            ),
        ])
        .unwrap();
        assert_eq!(fs::read(&a).unwrap(), b"new a");
        assert_eq!(fs::read(&b).unwrap(), b"new b");
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 2);
    }
}
