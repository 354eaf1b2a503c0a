/* The OTG_FS core's registers that usb_otg_fs.c uses, device mode only, from RM0090 (Rev 19)
 * section 34.16 (register map 34.16.1; global registers 34.16.2, device registers 34.16.4, power
 * and clock gating 34.16.5). Base 0x50000000 on AHB2; the data FIFO windows are 4 KB each from
 * +0x1000 (34.16.1: a write to window x pushes into IN endpoint x's TxFIFO, a read from any window
 * pops the shared RxFIFO). Bit positions as plain constants, like stm32f4_regs.h. */
#ifndef USB_OTG_FS_REGS_H
#define USB_OTG_FS_REGS_H

#include <stdint.h>

#include "stm32f4_regs.h"

#define OTG_FS_BASE 0x50000000u
#define OTG_FS_ENDPOINTS 4u /* EP0 and 3 IN + 3 OUT (34.2) */
#define OTG_FS_FIFO_WORDS 320u /* the 1.25 KB of data FIFO RAM (34.11) */

/* core global registers (34.16.2), offsets 0x000-0x03C */
typedef struct {
    REG GOTGCTL, GOTGINT, GAHBCFG, GUSBCFG, GRSTCTL, GINTSTS, GINTMSK, GRXSTSR, GRXSTSP, GRXFSIZ;
    REG DIEPTXF0; /* device mode name of HNPTXFSIZ (0x028) */
    REG HNPTXSTS, RES0[2];
    REG GCCFG; /* 0x038 */
    REG CID;   /* 0x03C */
    REG RES1[48];
    REG HPTXFSIZ;   /* 0x100 */
    REG DIEPTXF[3]; /* 0x104..0x10C: DIEPTXF1..3 */
} otg_fs_global_regs;
#define OTG_FS ((otg_fs_global_regs *)OTG_FS_BASE)

/* device registers (34.16.4), from +0x800 */
typedef struct {
    REG DCFG, DCTL, DSTS, RES0, DIEPMSK, DOEPMSK, DAINT, DAINTMSK, RES1[2], DVBUSDIS, DVBUSPULSE, RES2,
        DIEPEMPMSK;
} otg_fs_device_regs;
#define OTG_FS_DEVICE ((otg_fs_device_regs *)(OTG_FS_BASE + 0x800u))

/* one endpoint's block: IN at +0x900 + 0x20 x, OUT at +0xB00 + 0x20 x */
typedef struct {
    REG CTL, RES0, INT, RES1, TSIZ, RES2, TXFSTS, RES3; /* TXFSTS: IN only (DTXFSTSx) */
} otg_fs_ep_regs;
#define OTG_FS_IN(x) ((otg_fs_ep_regs *)(OTG_FS_BASE + 0x900u + 0x20u * (x)))
#define OTG_FS_OUT(x) ((otg_fs_ep_regs *)(OTG_FS_BASE + 0xB00u + 0x20u * (x)))
#define OTG_FS_PCGCCTL (*(REG *)(OTG_FS_BASE + 0xE00u))
#define OTG_FS_FIFO(x) (*(REG *)(OTG_FS_BASE + 0x1000u * ((x) + 1u)))

/* GAHBCFG */
#define OTG_GAHBCFG_GINTMSK (1u << 0)
#define OTG_GAHBCFG_TXFELVL (1u << 7)
/* GUSBCFG */
#define OTG_GUSBCFG_PHYSEL (1u << 6)
#define OTG_GUSBCFG_TRDT_SHIFT 10
#define OTG_GUSBCFG_TRDT_MASK (0xFu << 10)
#define OTG_GUSBCFG_FHMOD (1u << 29)
#define OTG_GUSBCFG_FDMOD (1u << 30)
/* GRSTCTL */
#define OTG_GRSTCTL_CSRST (1u << 0)
#define OTG_GRSTCTL_RXFFLSH (1u << 4)
#define OTG_GRSTCTL_TXFFLSH (1u << 5)
#define OTG_GRSTCTL_TXFNUM_SHIFT 6
#define OTG_GRSTCTL_TXFNUM_ALL (0x10u << 6)
#define OTG_GRSTCTL_AHBIDL (1u << 31)
/* GINTSTS / GINTMSK */
#define OTG_GINT_CMOD (1u << 0)
#define OTG_GINT_MMIS (1u << 1)
#define OTG_GINT_OTGINT (1u << 2)
#define OTG_GINT_SOF (1u << 3)
#define OTG_GINT_RXFLVL (1u << 4)
#define OTG_GINT_GINAKEFF (1u << 6)
#define OTG_GINT_GONAKEFF (1u << 7)
#define OTG_GINT_ESUSP (1u << 10)
#define OTG_GINT_USBSUSP (1u << 11)
#define OTG_GINT_USBRST (1u << 12)
#define OTG_GINT_ENUMDNE (1u << 13)
#define OTG_GINT_IEPINT (1u << 18)
#define OTG_GINT_OEPINT (1u << 19)
#define OTG_GINT_WKUPINT (1u << 31)
/* GRXSTSR / GRXSTSP, device mode */
#define OTG_GRXSTS_EPNUM(s) ((s) & 0xFu)
#define OTG_GRXSTS_BCNT(s) (((s) >> 4) & 0x7FFu)
#define OTG_GRXSTS_PKTSTS(s) (((s) >> 17) & 0xFu)
#define OTG_PKTSTS_GLOBAL_OUT_NAK 1u
#define OTG_PKTSTS_OUT_DATA 2u
#define OTG_PKTSTS_OUT_DONE 3u
#define OTG_PKTSTS_SETUP_DONE 4u
#define OTG_PKTSTS_SETUP_DATA 6u
/* GCCFG */
#define OTG_GCCFG_PWRDWN (1u << 16)
#define OTG_GCCFG_VBUSASEN (1u << 18)
#define OTG_GCCFG_VBUSBSEN (1u << 19)
#define OTG_GCCFG_NOVBUSSENS (1u << 21)
/* DCFG */
#define OTG_DCFG_DSPD_FS (3u << 0) /* full speed, the internal PHY */
#define OTG_DCFG_NZLSOHSK (1u << 2)
#define OTG_DCFG_DAD_SHIFT 4
#define OTG_DCFG_DAD_MASK (0x7Fu << 4)
/* DCTL */
#define OTG_DCTL_SDIS (1u << 1)
#define OTG_DCTL_SGINAK (1u << 7)
#define OTG_DCTL_CGINAK (1u << 8)
#define OTG_DCTL_SGONAK (1u << 9)
#define OTG_DCTL_CGONAK (1u << 10)
/* DSTS */
#define OTG_DSTS_ENUMSPD_MASK (3u << 1)
/* DIEPMSK / DIEPINTx, DOEPMSK / DOEPINTx */
#define OTG_EPINT_XFRC (1u << 0)
#define OTG_EPINT_EPDISD (1u << 1)
#define OTG_DIEPINT_TOC (1u << 3)
#define OTG_DIEPINT_INEPNE (1u << 6)
#define OTG_DOEPINT_STUP (1u << 3)
#define OTG_DOEPINT_OTEPDIS (1u << 4)
/* DAINT / DAINTMSK */
#define OTG_DAINT_IN(x) (1u << (x))
#define OTG_DAINT_OUT(x) (1u << (16u + (x)))
/* DIEPCTLx / DOEPCTLx */
#define OTG_EPCTL_MPSIZ_MASK 0x7FFu
#define OTG_EPCTL0_MPSIZ_64 0u /* EP0: MPSIZ[1:0] = 00 is 64 bytes */
#define OTG_EPCTL_USBAEP (1u << 15)
#define OTG_EPCTL_DPID (1u << 16)
#define OTG_EPCTL_NAKSTS (1u << 17)
#define OTG_EPCTL_EPTYP_SHIFT 18
#define OTG_EPCTL_EPTYP_BULK (2u << 18)
#define OTG_EPCTL_EPTYP_INTERRUPT (3u << 18)
#define OTG_EPCTL_STALL (1u << 21)
#define OTG_EPCTL_TXFNUM_SHIFT 22
#define OTG_EPCTL_CNAK (1u << 26)
#define OTG_EPCTL_SNAK (1u << 27)
#define OTG_EPCTL_SD0PID (1u << 28)
#define OTG_EPCTL_EPDIS (1u << 30)
#define OTG_EPCTL_EPENA (1u << 31)
/* DIEPTSIZx / DOEPTSIZx */
#define OTG_TSIZ_PKTCNT_1 (1u << 19)
#define OTG_DOEPTSIZ0_STUPCNT_3 (3u << 29)
/* DTXFSTSx */
#define OTG_DTXFSTS_INEPTFSAV(v) ((v) & 0xFFFFu)
/* PCGCCTL */
#define OTG_PCGCCTL_STPPCLK (1u << 0)
#define OTG_PCGCCTL_GATEHCLK (1u << 1)

/* RCC and the NVIC line (RM0090 7.3.11, table 61) */
#define RCC_AHB2ENR_OTGFS (1u << 7)
#define IRQ_OTG_FS 67

#endif /* USB_OTG_FS_REGS_H */
