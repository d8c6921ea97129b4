# x86 SIMD fused attention (attention_x86.h): one translation unit per instruction set, each
# compiled with its own flags only (nothing else in vedet_core sees them).
set(_vedet_att_avx2 ${CMAKE_CURRENT_LIST_DIR}/attention_avx2.cc)
set(_vedet_att_avxvnni ${CMAKE_CURRENT_LIST_DIR}/attention_avxvnni.cc)
set(_vedet_att_avx512 ${CMAKE_CURRENT_LIST_DIR}/attention_avx512vnni.cc)
target_sources(vedet_core PRIVATE ${_vedet_att_avx2} ${_vedet_att_avxvnni} ${_vedet_att_avx512})
set_source_files_properties(${_vedet_att_avx2} PROPERTIES COMPILE_OPTIONS "-mavx2;-mfma")
set_source_files_properties(${_vedet_att_avxvnni} PROPERTIES COMPILE_OPTIONS
  "-mavx2;-mfma;-mavxvnni")
set_source_files_properties(${_vedet_att_avx512} PROPERTIES COMPILE_OPTIONS
  "-mavx512f;-mavx512bw;-mavx512dq;-mavx512vl;-mavx512vnni;-mavx2;-mfma")
unset(_vedet_att_avx2)
unset(_vedet_att_avxvnni)
unset(_vedet_att_avx512)
