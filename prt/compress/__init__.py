"""Compression of transfer: clustered PCA (:mod:`prt.compress.cpca`, the fit) and its
application to every transfer kind (:mod:`prt.compress.transfer`), whose results are the
compressed kinds of :mod:`prt.kinds.cpca`."""
