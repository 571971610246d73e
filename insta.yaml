test:
  unreferenced: reject
behavior:
  force_update: false
