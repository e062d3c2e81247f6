"""Package data: the networks made by ``bbverify acasxu build`` (a package so that wheels carry the files)."""
