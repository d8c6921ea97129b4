# vedet-eval's library part (nuScenes detection metric), compiled into vedet_host.
target_sources(vedet_host PRIVATE
  ${CMAKE_CURRENT_LIST_DIR}/eval.cc
  ${CMAKE_CURRENT_LIST_DIR}/eval_io.cc)
