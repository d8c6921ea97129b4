# Checkpoint readers (torch.save zip archives and safetensors), part of vedet_host.
target_sources(vedet_host PRIVATE
  checkpoint.cc
  checkpoint_error.cc
  dtype.cc
  pickle_vm.cc
  safetensors.cc
  torch_zip.cc
  zip_archive.cc)
