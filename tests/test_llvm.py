"""Choosing a libLLVM that Dr.Jit accepts (without loading one)."""

import pytest

from timebound import _llvm


@pytest.mark.parametrize("path,version", [
    ("/usr/lib/x86_64-linux-gnu/libLLVM-15.so.1", 15),
    ("/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1", 19),
    ("/usr/lib/llvm-17/lib/libLLVM.so", 17),
    ("/usr/lib/x86_64-linux-gnu/libLLVM-14.0.6.so.1", 14),
    ("/opt/lib/libLLVM.dylib", None),
])
def test_library_version(path, version):
    assert _llvm.library_version(path) == version


def test_newest_suitable_skips_old_versions():
    found = {"/a/libLLVM-15.so": 15, "/a/libLLVM-16.so": 16, "/a/libLLVM-18.so": 18,
             "/a/libLLVM.so.19.1": 19, "/b/libLLVM.dylib": None}
    assert _llvm.newest_suitable(found) == "/a/libLLVM.so.19.1"
    assert _llvm.newest_suitable({"/a/libLLVM-15.so": 15}) is None


def test_no_suitable_library_is_a_clear_error(monkeypatch):
    monkeypatch.delenv("DRJIT_LIBLLVM_PATH", raising=False)
    monkeypatch.setattr(_llvm, "installed_libraries",
                        lambda: {"/usr/lib/libLLVM-15.so.1": 15, "/usr/lib/libLLVM-14.so": 14})
    with pytest.raises(_llvm.LLVMNotFoundError) as info:
        _llvm.configure()
    message = str(info.value)
    assert "LLVM 15" in message and "LLVM 14" in message and "libllvm19" in message


def test_user_path_of_a_crashing_version_is_refused(monkeypatch, tmp_path):
    library = tmp_path / "libLLVM-16.so.1"
    library.write_bytes(b"")
    monkeypatch.setenv("DRJIT_LIBLLVM_PATH", str(library))
    with pytest.raises(_llvm.LLVMNotFoundError, match="LLVM 16"):
        _llvm.configure()


def test_configure_sets_the_path_it_chose(monkeypatch, tmp_path):
    library = tmp_path / "libLLVM.so.19.1"
    library.write_bytes(b"")
    monkeypatch.delenv("DRJIT_LIBLLVM_PATH", raising=False)
    monkeypatch.setattr(_llvm, "installed_libraries", lambda: {str(library): 19})
    assert _llvm.configure() == str(library)
    import os
    assert os.environ["DRJIT_LIBLLVM_PATH"] == str(library)
