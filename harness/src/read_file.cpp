#include "read_file.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include "common.hpp"

namespace spoh {

std::string read_file(const std::string &path, size_t max_bytes) {
    // Opened non-blocking and checked with fstat before anything is read, so a
    // FIFO without a writer or a device cannot block or feed an endless file.
    const int fd = ::open(path.c_str(), O_RDONLY | O_NONBLOCK | O_NOCTTY | O_CLOEXEC);
    if (fd < 0) throw HarnessError("cannot read " + path + " (" + std::strerror(errno) + ")");
    struct FdCloser {
        int fd;
        ~FdCloser() { ::close(fd); }
    } closer{fd};
    struct stat st {};
    if (::fstat(fd, &st) != 0) throw HarnessError("cannot read " + path + " (" + std::strerror(errno) + ")");
    if (S_ISDIR(st.st_mode)) throw HarnessError(path + " is a directory, not a file");
    if (!S_ISREG(st.st_mode)) throw HarnessError(path + " is not a regular file (a FIFO, device or socket)");
    std::string out;
    char buf[65536];
    for (;;) {
        const ssize_t n = ::read(fd, buf, sizeof buf);
        if (n < 0) {
            if (errno == EINTR) continue;
            throw HarnessError("cannot read " + path + " (" + std::strerror(errno) + ")");
        }
        if (n == 0) break;
        out.append(buf, static_cast<size_t>(n));
        if (out.size() > max_bytes) {
            throw HarnessError(path + " is larger than " + std::to_string(max_bytes) + " bytes");
        }
    }
    return out;
}

}  // namespace spoh
