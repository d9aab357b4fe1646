#include "outdir.hpp"

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>
#include <vector>

#include "common.hpp"

namespace fs = std::filesystem;

namespace spoh {

namespace {

// The process's umask, read without changing it: umask(2) can only be read
// by setting it, and another thread creating a file in between would get
// the temporary value. Linux reports it in /proc/self/status.
mode_t current_umask() {
    if (std::FILE *f = std::fopen("/proc/self/status", "r")) {
        char line[256];
        unsigned mask = 0;
        bool found = false;
        while (std::fgets(line, sizeof line, f)) {
            if (std::sscanf(line, "Umask: %o", &mask) == 1) {
                found = true;
                break;
            }
        }
        std::fclose(f);
        if (found) return static_cast<mode_t>(mask);
    }
    const mode_t mask = ::umask(022);
    ::umask(mask);
    return mask;
}

// mkdtemp and mkstemp create private entries (0700, 0600), right while they
// are being written; what is committed gets the mode any new folder or file
// of the user's gets.
void chmod_as_new(const fs::path &p, mode_t base) {
    if (::chmod(p.c_str(), base & ~current_umask()) != 0) {
        throw HarnessError("cannot set the mode of " + p.string() + ": " + std::strerror(errno));
    }
}

}  // namespace

StagedDir::StagedDir(const fs::path &dest) : dest_(dest) {
    if (dest_.filename().empty() || dest_.filename() == "." || dest_.filename() == "..") {
        throw HarnessError("results folder " + dest_.string() + " must name a folder");
    }
    const fs::path parent = dest_.parent_path().empty() ? fs::path(".") : dest_.parent_path();
    std::error_code ec;
    fs::create_directories(parent, ec);
    if (ec) throw HarnessError("cannot create " + parent.string() + ": " + ec.message());
    std::string tmpl = (parent / ("." + dest_.filename().string() + ".tmp-XXXXXX")).string();
    std::vector<char> buf(tmpl.begin(), tmpl.end());
    buf.push_back('\0');
    if (!::mkdtemp(buf.data())) throw HarnessError("cannot create a folder in " + parent.string() + ": " + std::strerror(errno));
    tmp_ = buf.data();
}

StagedDir::~StagedDir() {
    if (committed_) return;
    std::error_code ec;
    fs::remove_all(tmp_, ec);  // never follows symlinks
}

void StagedDir::commit() {
    if (committed_) return;
    chmod_as_new(tmp_, 0777);
    std::error_code ec;
    const bool exists = fs::exists(fs::symlink_status(dest_, ec));
    if (exists) {
        // Swap atomically: the old destination (whatever it is, a symlink is
        // moved as a link) ends up at the temporary name and is removed.
        if (::renameat2(AT_FDCWD, tmp_.c_str(), AT_FDCWD, dest_.c_str(), RENAME_EXCHANGE) != 0) {
            // A file system without RENAME_EXCHANGE: move the old one aside first.
            const fs::path old = tmp_.string() + ".old";
            fs::rename(dest_, old, ec);
            if (ec) throw HarnessError("cannot replace " + dest_.string() + ": " + ec.message());
            fs::rename(tmp_, dest_, ec);
            if (ec) {
                std::error_code back;
                fs::rename(old, dest_, back);
                throw HarnessError("cannot move the results into " + dest_.string() + ": " + ec.message());
            }
            fs::remove_all(old, ec);
        } else {
            fs::remove_all(tmp_, ec);
        }
    } else {
        fs::rename(tmp_, dest_, ec);
        if (ec) throw HarnessError("cannot move the results into " + dest_.string() + ": " + ec.message());
    }
    committed_ = true;
}

StagedFile::StagedFile(const fs::path &dest) : dest_(dest) {
    if (dest_.filename().empty() || dest_.filename() == "." || dest_.filename() == "..") {
        throw HarnessError("output " + dest_.string() + " must name a file");
    }
    std::error_code ec;
    if (fs::is_directory(fs::symlink_status(dest_, ec))) throw HarnessError("output " + dest_.string() + " is a folder");
    const fs::path parent = dest_.parent_path().empty() ? fs::path(".") : dest_.parent_path();
    std::string tmpl = (parent / ("." + dest_.filename().string() + ".tmp-XXXXXX")).string();
    std::vector<char> buf(tmpl.begin(), tmpl.end());
    buf.push_back('\0');
    const int fd = ::mkstemp(buf.data());
    if (fd < 0) throw HarnessError("cannot create a file in " + parent.string() + ": " + std::strerror(errno));
    ::close(fd);
    tmp_ = buf.data();
}

StagedFile::~StagedFile() {
    if (committed_) return;
    std::error_code ec;
    fs::remove(tmp_, ec);
}

void StagedFile::commit() {
    if (committed_) return;
    chmod_as_new(tmp_, 0666);
    std::error_code ec;
    fs::rename(tmp_, dest_, ec);  // replaces a file or a symlink itself, never its target
    if (ec) throw HarnessError("cannot write " + dest_.string() + ": " + ec.message());
    committed_ = true;
}

}  // namespace spoh
