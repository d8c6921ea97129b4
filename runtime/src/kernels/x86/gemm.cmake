# x86 SIMD GEMM kernels (included from runtime/CMakeLists.txt inside if(VEDET_ARCH_X86)): one
# translation unit per instruction set, each compiled with its own flags; nothing else gets them.
set(_vedet_gemm_x86_dir ${CMAKE_CURRENT_LIST_DIR})
# The x86 backends' tables (backends_x86.cc) take the kernels' addresses: baseline flags.
target_sources(vedet_core PRIVATE
  ${_vedet_gemm_x86_dir}/backends_x86.cc
  ${_vedet_gemm_x86_dir}/gemm_avx2.cc
  ${_vedet_gemm_x86_dir}/gemm_avxvnni.cc
  ${_vedet_gemm_x86_dir}/gemm_avx512vnni.cc)
set_source_files_properties(${_vedet_gemm_x86_dir}/gemm_avx2.cc PROPERTIES
  COMPILE_OPTIONS "-mavx2;-mfma")
set_source_files_properties(${_vedet_gemm_x86_dir}/gemm_avxvnni.cc PROPERTIES
  COMPILE_OPTIONS "-mavx2;-mfma;-mavxvnni")
set_source_files_properties(${_vedet_gemm_x86_dir}/gemm_avx512vnni.cc PROPERTIES
  COMPILE_OPTIONS "-mavx512f;-mavx512bw;-mavx512dq;-mavx512vl;-mavx512vnni;-mavx2;-mfma")
unset(_vedet_gemm_x86_dir)
