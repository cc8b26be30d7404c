"""What every stage shares; the bottom layer of shmp, all public.

- :mod:`shmp.core.errors`: the :class:`~shmp.core.errors.ShmpError` family;
  every error a user can cause names the file or option and what is wrong;
- :mod:`shmp.core.files`: inputs opened as regular files and read to a
  limit, writes that never go through what is not a regular file, lock
  files, temporary files named by their writer, bounded JSON;
- :mod:`shmp.core.labels`: the UMD label table (ids, names, colours, ranks);
- :mod:`shmp.core.features`: the raw feature kinds, their channels and the
  named feature sets;
- :mod:`shmp.core.options`: options that the commands and the experiments
  share (``--jobs``, ``--memory``, ``--scheduler``, ``--roi``, ``--max-pixels``);
- :mod:`shmp.core.runtime`: thread limits of numba, BLAS and OpenCV;
- :mod:`shmp.core.lifetime`: worker processes that end with their command;
- :mod:`shmp.core.cluster`: a Dask cluster for the length of a block;
- :mod:`shmp.core.parallel`: independent fits and task pools, local or on a cluster;
- :mod:`shmp.core.params`: the estimators' parameter checks;
- :mod:`shmp.core.version`: the version written into model files.
"""
