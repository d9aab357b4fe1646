// Results folders written safely: everything goes into a fresh temporary
// directory beside the destination (mkdtemp, so nothing in it can be a
// symlink planted beforehand), which is renamed into place once complete.
// A destination that already exists (a folder, a file or a symlink) is
// swapped out and removed without following it; a run that fails leaves the
// destination as it was.
#pragma once

#include <filesystem>
#include <string>

namespace spoh {

class StagedDir {
  public:
    explicit StagedDir(const std::filesystem::path &dest);
    ~StagedDir();
    StagedDir(const StagedDir &) = delete;
    StagedDir &operator=(const StagedDir &) = delete;
    // Where to write the files.
    const std::filesystem::path &path() const { return tmp_; }
    std::string file(const std::string &name) const { return (tmp_ / name).string(); }
    const std::filesystem::path &dest() const { return dest_; }
    // Move the folder into place (once).
    void commit();

  private:
    std::filesystem::path dest_, tmp_;
    bool committed_ = false;
};

// One output file written the same way: a fresh temporary file beside the
// destination (mkstemp), renamed over it once complete (a symlink there is
// replaced, not followed); removed if never committed.
class StagedFile {
  public:
    explicit StagedFile(const std::filesystem::path &dest);
    ~StagedFile();
    StagedFile(const StagedFile &) = delete;
    StagedFile &operator=(const StagedFile &) = delete;
    std::string path() const { return tmp_.string(); }
    void commit();

  private:
    std::filesystem::path dest_, tmp_;
    bool committed_ = false;
};

}  // namespace spoh
