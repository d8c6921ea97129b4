// plan_arena: try_plan_arena for the host, reporting through vedet::Error.
#include "vedet/error.h"
#include "vedet/plan.h"

namespace vedet {

ArenaPlan plan_arena(const std::vector<BufferRequest>& requests) {
  ArenaPlan plan;
  if (std::string e = try_plan_arena(requests, &plan); !e.empty()) throw Error(e);
  return plan;
}

}  // namespace vedet
