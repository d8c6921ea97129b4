// The version of this build: the release number and the git commit it was built from.
#pragma once

namespace vedet {

const char* version();   // "0.1.0"
const char* git_hash();  // 12 hex digits, "-dirty" when built with uncommitted changes, or "unknown"
const char* version_line();  // "0.1.0 (git 0123456789ab)"

}  // namespace vedet
