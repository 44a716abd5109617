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

#endif
