#include "vedet/version.h"

#include "vedet_git_hash.h"  // generated at build time (cmake/version.cmake)

#ifndef VEDET_VERSION
#error "VEDET_VERSION is set by the build"
#endif

namespace vedet {

const char* version() { return VEDET_VERSION; }
const char* git_hash() { return VEDET_GIT_HASH; }
const char* version_line() { return VEDET_VERSION " (git " VEDET_GIT_HASH ")"; }

}  // namespace vedet
