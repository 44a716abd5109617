// Minimal declaration of the LAMMPS plugin registration interface.
// The PyPI wheel ships no lammpsplugin.h, so we declare the (stable, C-layout)
// struct ourselves; its layout follows the LAMMPS plugin documentation.
#ifndef FIBRE_PLUGIN_H
#define FIBRE_PLUGIN_H

extern "C" {
typedef void *(fibre_plugin_factory1)(void *);
typedef void *(fibre_plugin_factory2)(void *, int, char **);
typedef struct {
  const char *version;
  const char *style;
  const char *name;
  const char *info;
  const char *author;
  union {
    fibre_plugin_factory1 *v1;
    fibre_plugin_factory2 *v2;
  } creator;
  void *handle;
} fibre_plugin_t;
typedef void (*fibre_plugin_regfunc)(fibre_plugin_t *, void *);
}

// Fill the struct and hand it to LAMMPS (the body of every lammpsplugin_init). Exactly one
// of v1 (pair, angle: creator(lmp)) and v2 (fix: creator(lmp, argc, argv)) is non-null.
inline void fibre_plugin_register(void *lmp, void *handle, void *regfunc, const char *version,
                                  const char *style, const char *name, const char *info,
                                  fibre_plugin_factory1 *v1, fibre_plugin_factory2 *v2)
{
  fibre_plugin_t plugin;
  plugin.version = version;    // built against this very library
  plugin.style = style;
  plugin.name = name;
  plugin.info = info;
  plugin.author = "fibrelammps developers";
  if (v1)
    plugin.creator.v1 = v1;
  else
    plugin.creator.v2 = v2;
  plugin.handle = handle;
  (*(fibre_plugin_regfunc) regfunc)(&plugin, lmp);
}

#endif
